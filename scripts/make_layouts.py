#!/usr/bin/env python3
"""Generate the shipped marker layouts (python/hoikit/data/layouts/*.json) from anatomy.

    .venv/bin/python scripts/make_layouts.py [--render out/layouts]

Each marker is placed by a rule written from the marker set's published placement guide (the
Vicon Plug-in Gait marker descriptions, and the CMU set that follows them): a point inside the
body, given by the body's joints, and a direction; the marker's vertex is where a ray from that
point along that direction leaves the skin, restricted to the body part the marker belongs to
(skinning weight ≥ 0.5 on the part's joints, so a ray never lands on a neighbouring limb).
Directions are in model axes: +X the subject's left, +Y up, +Z forward. The same rules place the
body markers of the synthetic test body, whose dense layout adds more body markers, markers
glued on every finger and on the face.

``--render DIR`` draws every layout on its body with labels (front, left side and back views)
with Workbench, so the choices can be checked by eye: ``DIR/<layout>_<view>.png``.
"""
from __future__ import annotations

import argparse
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "python"))

import hoikit  # noqa: E402
from hoikit import layouts  # noqa: E402

OUT = REPO / "python" / "hoikit" / "data" / "layouts"
UP, FRONT, LEFT = np.eye(3)[1], np.eye(3)[2], np.eye(3)[0]
SIDES = (("L", "left", 1.0), ("R", "right", -1.0))


def unit(v):
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v)


@dataclass
class Body:
    """A model's rest pose with the lookups the rules need."""
    model: object

    def __post_init__(self):
        m = self.model
        self.verts = m.v_template.astype(np.float64)
        self.faces = m.faces
        self.weights = m.weights
        self.names = m.joint_names
        self.J = dict(zip(self.names, m.joints_rest().astype(np.float64)))
        self.height = float(np.ptp(self.verts[:, 1]))
        self.floor = float(self.verts[:, 1].min())

    def j(self, name):
        return self.J[name]

    def lerp(self, a, b, t):
        return (1 - t) * self.J[a] + t * self.J[b]

    def region(self, joints) -> np.ndarray:
        """Vertices weighted ≥ 0.5 on these joints (names, or name prefixes ending in '*')."""
        ids = [i for i, n in enumerate(self.names)
               if any(n == p or (p.endswith("*") and n.startswith(p[:-1])) for p in joints)]
        return self.weights[:, ids].sum(axis=1) >= 0.5

    def first_hit(self, origin, direction, joints) -> tuple[int, np.ndarray]:
        """Where the ray leaves the part's surface (first hit): the face index and the point."""
        mask = self.region(joints)
        face_ids = np.flatnonzero(mask[self.faces].all(axis=1))
        t = ray_hits(origin, unit(direction), self.verts[self.faces[face_ids]])
        if not np.isfinite(t).any():
            raise ValueError(f"ray from {np.round(origin, 3)} along {np.round(direction, 2)} misses {joints}")
        k = int(np.nanargmin(t))
        return int(face_ids[k]), origin + t[k] * unit(direction)

    def hit(self, origin, direction, joints) -> tuple[int, np.ndarray]:
        """The first hit as a face index and barycentric weights."""
        face, point = self.first_hit(origin, direction, joints)
        a, b, c = self.verts[self.faces[face]]
        w = np.linalg.lstsq(np.stack([b - a, c - a], axis=1), point - a, rcond=None)[0]
        return face, np.array([1.0 - w.sum(), w[0], w[1]])

    def cast(self, origin, direction, joints) -> int:
        """The vertex nearest to the first hit."""
        face, point = self.first_hit(origin, direction, joints)
        corners = self.faces[face]
        return int(corners[np.argmin(np.linalg.norm(self.verts[corners] - point, axis=1))])


def ray_hits(origin, d, tri) -> np.ndarray:
    """Möller–Trumbore for one ray against (T, 3, 3) triangles: distance t > 0 or NaN."""
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    p = np.cross(d, e2)
    det = np.einsum("ij,ij->i", e1, p)
    ok = np.abs(det) > 1e-12
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    s = origin - tri[:, 0]
    u = np.einsum("ij,ij->i", s, p) * inv
    q = np.cross(s, e1)
    v = (q @ d) * inv
    t = np.einsum("ij,ij->i", e2, q) * inv
    hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 1e-6)
    return np.where(hit, t, np.nan)


# ------------------------------------------------------------------------------------- rules
# A rule: (label, part, origin, direction, region joints[, offset]); offset None = suit default.

HEAD = ["head", "jaw", "neck", "*eye*"]
TORSO = ["pelvis", "spine*", "neck", "*collar"]


@dataclass(frozen=True)
class Placement:
    """Where along its segment a marker set puts the markers that labs place asymmetrically
    (fractions from the proximal joint, per side), and the marker set's own names.

    The fractions follow the placements seen in each set's real captures (tests/data: CMU 02_05
    and the pyCGM Plug-in Gait trial: the distances between markers, relative to segment
    lengths); Stage I of the body fit refines every marker's place per subject anyway.
    """
    upa: dict  # shoulder → elbow
    frm: dict  # elbow → wrist
    thi: dict  # hip → knee
    tib: dict  # knee → ankle
    shank: str = "TIB"
    back: str = "RBAK"
    waist: tuple = ("ASI", "PSI")
    psis_spread: float = 0.3  # × hip-joint x: PSIS dimples are close to the sacrum
    psis_height: float = 0.17  # above the hip joints, × pelvis-to-neck height
    asis_height: float = 0.14  # likewise for the front (ASIS) markers
    c7_height: float = 0.6  # C7: shoulder → neck joint height fraction
    t10_drop: float = 0.125  # T10 below C7, × body height
    strn_drop: float = 0.08  # STRN below CLAV, × body height
    strn_below_t10: float | None = None  # instead: STRN this far below T10, × body height
    clav_height: float = 0.15  # CLAV (jugular notch): shoulder → neck joint height fraction
    back_spot: tuple = (0.45, 0.8)  # the scapula marker: × shoulder x, pelvis → neck fraction
    front_head: tuple = (0.62, 0.08, 0.78)  # direction from the head's centre (left side)
    back_head: tuple = (0.75, 0.0, -0.66)
    wrist_offset: float | None = None  # wrist-bar markers stand off the skin (None: suit default)
    metatarsal5: bool = False


PIG = Placement(upa={"L": 0.63, "R": 0.62}, frm={"L": 0.52, "R": 0.36}, thi={"L": 0.45, "R": 0.4},
                tib={"L": 0.28, "R": 0.3}, back_spot=(0.45, 0.7), front_head=(0.45, 0.08, 0.89),
                back_head=(0.45, 0.0, -0.89))
# CMU's wrist bars are wide (WRA–WRB is 148 mm in 02_05; 62 mm on the Plug-in Gait one): their
# ends stand off the skin. The trunk and head landmarks follow where CMU's markers sit on CMU's
# own segments: in the segment frames of CMU's skeleton solve of 02_05 (tests/data/bvh), the
# head band (front − back markers) rises 30.0° towards the front, the belt's front and back
# waist markers are level (0.0°), STRN sits 7.7° above T10 and CLAV 21.5° below C7 (seen from
# the side, front minus back). These rules give 30.7°, 0.0°, 8.1° and −21.9° on the open body
# (the xiphoid at about T9, a spinous process lower than its vertebra, agrees); the earlier
# guesses (16.7°, 9.6°, 24.1°, −16.2°) tilted the fitted head, pelvis and chest.
CMU = Placement(upa={"L": 0.61, "R": 0.26}, frm={"L": 0.44, "R": 0.37}, thi={"L": 0.66, "R": 0.5},
                tib={"L": 0.62, "R": 0.28}, shank="SHN", back="RBAC", waist=("FWT", "BWT"),
                psis_spread=0.22, asis_height=0.19, psis_height=0.18, strn_below_t10=-0.013,
                c7_height=0.9, t10_drop=0.12, back_spot=(0.6, 0.85),
                front_head=(0.75, 0.15, 0.66), back_head=(1.2, -1.1, -0.7), wrist_offset=0.065,
                metatarsal5=True)


def head_rules(b: Body, p: Placement):
    """Plug-in Gait head band: front markers over the temples, back markers in the same
    horizontal plane on the back of the head."""
    top = b.verts[:, 1].max()
    centre = b.j("head") + 0.35 * (top - b.j("head")[1]) * UP
    centre[2] = b.j("head")[2]
    rules = []
    for s, _, x in SIDES:
        rules.append((f"{s}FHD", "head", centre, unit(np.multiply(p.front_head, [x, 1, 1])), HEAD))
        rules.append((f"{s}BHD", "head", centre, unit(np.multiply(p.back_head, [x, 1, 1])), HEAD))
    return rules


def midline(b: Body, y):
    """A point on the body's midline at height y, inside the torso."""
    return np.array([0.0, y, b.lerp("pelvis", "neck", 0.5)[2]])


def trunk_rules(b: Body, p: Placement):
    """C7 / T10 spinous processes, jugular notch (CLAV), sternum (STRN), the right-scapula
    asymmetry marker, and per side the acromio-clavicular joint (SHO)."""
    shoulder_y, neck_y = b.j("left_shoulder")[1], b.j("neck")[1]
    c7 = midline(b, shoulder_y + p.c7_height * (neck_y - shoulder_y))
    clav = midline(b, shoulder_y + p.clav_height * (neck_y - shoulder_y))
    # T10 sits ≈ 12 % of body height below C7 in both sets' captures.
    t10 = midline(b, c7[1] - p.t10_drop * b.height)
    strn_y = clav[1] - p.strn_drop * b.height if p.strn_below_t10 is None else t10[1] - p.strn_below_t10 * b.height
    strn = midline(b, strn_y)
    scapula = midline(b, b.lerp("pelvis", "neck", p.back_spot[1])[1])
    scapula[0] = p.back_spot[0] * b.j("right_shoulder")[0]
    rules = [
        ("C7", "torso", c7, unit([0, 0.35, -1]), TORSO + ["head"]),
        ("T10", "torso", t10, -FRONT, TORSO),
        ("CLAV", "torso", clav, unit([0, 0.2, 1]), TORSO),
        ("STRN", "torso", strn, FRONT, TORSO),
        (p.back, "torso", scapula, unit([-0.15, 0, -1]), TORSO + ["right_collar"]),
    ]
    for s, side, x in SIDES:
        acromion = b.lerp(f"{side}_collar", f"{side}_shoulder", 0.85)
        rules.append((f"{s}SHO", "torso", acromion, unit([0.15 * x, 1, -0.05]),
                      [f"{side}_collar", f"{side}_shoulder", "spine3"]))
    return rules


def pelvis_rules(b: Body, p: Placement):
    """ASIS: front of the pelvis above the hip joint; PSIS: the dimples either side of the sacrum.
    CMU's waist markers (FWT/BWT) sit at the same places on a belt."""
    rules = []
    span = b.j("neck")[1] - b.j("pelvis")[1]
    front, back = p.waist
    for s, side, x in SIDES:
        hip = b.j(f"{side}_hip")
        asis = np.array([0.85 * hip[0], hip[1] + p.asis_height * span, b.j("pelvis")[2]])
        psis = np.array([p.psis_spread * hip[0], hip[1] + p.psis_height * span, b.j("pelvis")[2]])
        region = ["pelvis", "spine1", f"{side}_hip"]
        rules.append((f"{s}{front}", "pelvis", asis, unit([0.25 * x, 0, 1]), region))
        rules.append((f"{s}{back}", "pelvis", psis, unit([0.15 * x, 0, -1]), region))
    return rules


def limb_frame(b: Body, a, c, side_sign):
    """(axis a→c, lateral): lateral is the part of out-and-up perpendicular to the limb, so
    legs get ±X, arms in an A-pose out and up, arms in a T-pose up."""
    axis = unit(b.j(c) - b.j(a))
    out = LEFT * side_sign + UP
    lateral = out - np.dot(out, axis) * axis
    return axis, unit(lateral)


def hand_frame(b: Body, side, x):
    """(along the hand, towards the thumb, dorsal normal) from the knuckle and thumb joints."""
    wrist = b.j(f"{side}_wrist")
    along = unit(b.j(f"{side}_middle1") - wrist)
    across = b.j(f"{side}_index1") - b.j(f"{side}_pinky1")
    thumbward = unit(across - np.dot(across, along) * along)
    dorsal = unit(np.cross(along, thumbward))
    # The back of the hand faces out and up in the rest pose (A-pose: palms towards the thighs;
    # T-pose: palms down).
    if np.dot(dorsal, x * LEFT + UP) < 0:
        dorsal = -dorsal
    return along, thumbward, dorsal


def arm_rules(b: Body, p: Placement):
    """Upper arm (UPA), lateral epicondyle (ELB), forearm (FRM), the wrist bar's thumb (WRA) and
    little-finger (WRB) ends, and FIN on the back of the hand behind the middle knuckle."""
    rules = []
    for s, side, x in SIDES:
        shoulder, elbow, wrist = (f"{side}_{n}" for n in ("shoulder", "elbow", "wrist"))
        _, lateral = limb_frame(b, shoulder, elbow, x)
        rules.append((f"{s}UPA", "arm", b.lerp(shoulder, elbow, p.upa[s]), unit(lateral - 0.3 * FRONT),
                      [shoulder, elbow]))
        rules.append((f"{s}ELB", "arm", b.j(elbow), unit(lateral - 0.35 * FRONT), [elbow, shoulder]))
        along, thumbward, dorsal = hand_frame(b, side, x)
        rules.append((f"{s}FRM", "arm", b.lerp(elbow, wrist, p.frm[s]), unit(dorsal + 0.3 * thumbward), [elbow]))
        bar = b.j(wrist) - 0.01 * along
        extra = () if p.wrist_offset is None else (p.wrist_offset,)
        rules.append((f"{s}WRA", "arm", bar, unit(thumbward + 0.2 * dorsal), [elbow, wrist], *extra))
        rules.append((f"{s}WRB", "arm", bar, unit(-thumbward + 0.2 * dorsal), [elbow, wrist], *extra))
        rules.append((f"{s}FIN", "hand", b.lerp(wrist, f"{side}_middle1", 0.8), dorsal, [wrist]))
    return rules


def leg_rules(b: Body, p: Placement):
    """Thigh (THI), knee flexion axis (KNE), shank (TIB / CMU SHN), lateral malleolus (ANK), heel
    at toe-marker height (HEE), 2nd metatarsal head (TOE), for CMU the 5th metatarsal head (MT5)."""
    rules = []
    for s, side, x in SIDES:
        hip, knee, ankle, foot = (f"{side}_{n}" for n in ("hip", "knee", "ankle", "foot"))
        _, lateral = limb_frame(b, hip, knee, x)
        rules.append((f"{s}THI", "leg", b.lerp(hip, knee, p.thi[s]), unit(lateral + 0.15 * FRONT), [hip]))
        rules.append((f"{s}KNE", "leg", b.j(knee), lateral, [knee, hip]))
        _, lateral = limb_frame(b, knee, ankle, x)
        rules.append((f"{s}{p.shank}", "leg", b.lerp(knee, ankle, p.tib[s]), unit(lateral + 0.3 * FRONT), [knee]))
        rules.append((f"{s}ANK", "leg", b.j(ankle), lateral, [ankle, knee]))
        rules += foot_rules(b, s, side, x, p.metatarsal5)
    return rules


def foot_rules(b: Body, s, side, x, metatarsal5):
    ankle, toe_base = b.j(f"{side}_ankle"), b.j(f"{side}_foot")
    region = [f"{side}_ankle", f"{side}_foot"]
    toe = np.array([toe_base[0] - 0.008 * x, max(toe_base[1], b.floor + 0.01), toe_base[2] - 0.01])
    heel = np.array([ankle[0], b.floor + 0.55 * (toe_base[1] - b.floor) + 0.02 * b.height, ankle[2]])
    rules = [(f"{s}TOE", "foot", toe, UP, region), (f"{s}HEE", "foot", heel, -FRONT, [f"{side}_ankle"])]
    if metatarsal5:
        mt5 = np.array([toe_base[0], max(toe_base[1] - 0.005, b.floor + 0.01), toe_base[2] - 0.035])
        rules.append((f"{s}MT5", "foot", mt5, unit([x, 0.1, 0]), region))
    return rules


def plugin_gait(b: Body):
    return head_rules(b, PIG) + trunk_rules(b, PIG) + arm_rules(b, PIG) + pelvis_rules(b, PIG) + leg_rules(b, PIG)


CMU_ORDER = ("LFHD RFHD LBHD RBHD C7 T10 CLAV STRN RBAC LSHO LUPA LELB LFRM LWRA LWRB LFIN RSHO RUPA RELB RFRM "
             "RWRA RWRB RFIN LFWT RFWT LBWT RBWT LTHI LKNE LSHN LANK LHEE LTOE LMT5 RTHI RKNE RSHN RANK RHEE "
             "RTOE RMT5").split()
PIG_ORDER = ("LFHD RFHD LBHD RBHD C7 T10 CLAV STRN RBAK LSHO LUPA LELB LFRM LWRA LWRB LFIN RSHO RUPA RELB RFRM "
             "RWRA RWRB RFIN LASI RASI LPSI RPSI LTHI LKNE LTIB LANK LHEE LTOE RTHI RKNE RTIB RANK RHEE "
             "RTOE").split()


def cmu41(b: Body):
    """The CMU set: Plug-in Gait's upper body, waist markers on a belt instead of ASIS/PSIS, a
    shin marker for the tibia one, and the 5th metatarsal heads."""
    return head_rules(b, CMU) + trunk_rules(b, CMU) + arm_rules(b, CMU) + pelvis_rules(b, CMU) + leg_rules(b, CMU)


def dense_extra(b: Body):
    """Body markers the dense layout adds to Plug-in Gait: top of head, medial elbow and knee,
    front of thigh and shin, scapulae, mid-clavicles, greater trochanters, 5th metatarsals."""
    top = b.j("head").copy()
    rules = [("ARIEL", "head", top, UP, HEAD),
             ("LBAK", "torso", np.array([-0.45 * b.j("right_shoulder")[0], *midline(b, b.lerp("pelvis", "neck", 0.8)[1])[1:]]),
              unit([0.15, 0, -1]), TORSO + ["left_collar"])]
    for s, side, x in SIDES:
        hip, knee, ankle = (f"{side}_{n}" for n in ("hip", "knee", "ankle"))
        _, lateral = limb_frame(b, f"{side}_shoulder", f"{side}_elbow", x)
        rules.append((f"{s}ELBM", "arm", b.j(f"{side}_elbow"), -lateral, [f"{side}_elbow", f"{side}_shoulder"]))
        _, lateral = limb_frame(b, hip, knee, x)
        rules.append((f"{s}KNEM", "leg", b.j(knee), -lateral, [knee, hip]))
        rules.append((f"{s}THIF", "leg", b.lerp(hip, knee, 0.4), FRONT, [hip]))
        rules.append((f"{s}SHNF", "leg", b.lerp(knee, ankle, 0.35), FRONT, [knee]))
        rules.append((f"{s}GTR", "pelvis", b.lerp(hip, knee, 0.06), lateral, [hip, "pelvis"]))
        clavicle = b.lerp(f"{side}_collar", f"{side}_shoulder", 0.45)
        rules.append((f"{s}CLV", "torso", clavicle, unit([0, 0.6, 1]), [f"{side}_collar", "spine3", "neck"]))
        rules += [r for r in foot_rules(b, s, side, x, True) if r[0] == f"{s}MT5"]
        rules.append((f"{s}SCAP", "torso", np.array([0.7 * b.j(f"{side}_shoulder")[0], *midline(b, b.lerp("pelvis", "neck", 0.9)[1])[1:]]),
                      -FRONT, TORSO + [f"{side}_collar"]))
    return rules


FINGERS = ("thumb", "index", "middle", "ring", "pinky")


def hand_rules(b: Body):
    """Markers glued on each hand (offset 0): the back of the hand at the index and little-finger
    knuckles, and each finger's proximal and distal phalanx (dorsal side)."""
    rules = []
    for s, side, x in SIDES:
        along, thumbward, dorsal = hand_frame(b, side, x)
        rules.append((f"{s}IHAND", "hand", b.lerp(f"{side}_wrist", f"{side}_index1", 0.95), dorsal,
                      [f"{side}_wrist"], 0.0))
        rules.append((f"{s}OHAND", "hand", b.lerp(f"{side}_wrist", f"{side}_pinky1", 0.95), dorsal,
                      [f"{side}_wrist"], 0.0))
        for finger in FINGERS:
            name = finger.upper()[:3]
            j1, j2, j3 = (f"{side}_{finger}{k}" for k in (1, 2, 3))
            tip = b.j(j3) + (b.j(j3) - b.j(j2)) * 0.6
            normal = dorsal if finger != "thumb" else unit(dorsal + 0.6 * thumbward)
            rules.append((f"{s}{name}1", "hand", b.lerp(j1, j2, 0.5), normal, [j1], 0.0))
            rules.append((f"{s}{name}3", "hand", 0.5 * (b.j(j3) + tip), normal, [j3], 0.0))
    return rules


def face_rules(b: Body):
    """Markers glued on the face (offset 0): forehead, brows, cheeks, chin and mouth corners."""
    eyes = 0.5 * (b.j("left_eye_smplhf") + b.j("right_eye_smplhf"))
    head = b.j("head")
    centre = np.array([0.0, eyes[1], head[2]])
    rules = [("FHEAD", "face", centre + 0.035 * UP, unit([0, 0.3, 1]), HEAD, 0.0),
             ("CHIN", "face", b.j("jaw") + 0.01 * FRONT, unit([0, -0.5, 1]), ["jaw", "head"], 0.0)]
    for s, side, x in SIDES:
        eye = b.j(f"{side}_eye_smplhf")
        rules.append((f"{s}BROW", "face", np.array([eye[0], eye[1] + 0.02, centre[2]]), unit([0.2 * x, 0.2, 1]),
                      HEAD, 0.0))
        rules.append((f"{s}CHEEK", "face", np.array([1.2 * eye[0], eye[1] - 0.03, centre[2]]),
                      unit([0.5 * x, 0, 1]), HEAD, 0.0))
        rules.append((f"{s}MOUTH", "face", b.j("jaw") + np.array([0.02 * x, 0.01, 0.0]), unit([0.4 * x, 0, 1]),
                      ["jaw", "head"], 0.0))
    return rules


def dense(b: Body):
    return plugin_gait(b) + dense_extra(b) + hand_rules(b) + face_rules(b)


# Landmarks of the rigid segments (layout key `segment`): the body fit may adapt them to the
# subject but not turn a segment's set as a whole, which would re-define that segment's angle.
SEGMENTS = {"head": ("LFHD", "RFHD", "LBHD", "RBHD"), "thorax": ("C7", "T10", "CLAV", "STRN"),
            "pelvis": ("LFWT", "RFWT", "LBWT", "RBWT", "LASI", "RASI", "LPSI", "RPSI")}


# Markers that labs place per subject (asymmetric heights on the limbs, the scapula marker; the
# ends of CMU's wide wrist bars, whose stand-off the skin offset only approximates): no
# landmark, so the fit slides them freely (layout key `free`).
FREE = ("UPA", "FRM", "FRA", "THI", "SHN", "TIB")
FREE_LABELS = ("RBAC", "RBAK")
FREE_BY_LAYOUT = {}


def segment_of(label: str) -> str | None:
    return next((s for s, labels in SEGMENTS.items() if label in labels), None)


def is_free(label: str, layout: str = "") -> bool:
    return label in FREE_LABELS + FREE_BY_LAYOUT.get(layout, ()) or (len(label) == 4 and label[0] in "LR"
                                                                      and label[1:] in FREE)


def place(b: Body, rules, order=None, exact=False, layout="") -> list[dict]:
    """Layout markers from rules: at the ray's exact surface point (``exact``: face +
    barycentrics) or at the vertex nearest to it."""
    markers = []
    for label, part, origin, direction, region, *offset in rules:
        origin = np.asarray(origin, float)
        if exact:
            face, bary = b.hit(origin, direction, region)
            bary = np.clip(np.round(bary, 4), 0.0, 1.0)
            bary[np.argmax(bary)] += 1.0 - bary.sum()
            entry = {"label": label, "face": face, "barycentric": [float(x) for x in bary], "part": part}
        else:
            entry = {"label": label, "vertex": b.cast(origin, direction, region), "part": part}
        if offset:
            entry["offset_m"] = offset[0]
        if segment_of(label):
            entry["segment"] = segment_of(label)
        if is_free(label, layout):
            entry["free"] = True
        markers.append(entry)
    if order is not None:
        by_label = {m["label"]: m for m in markers}
        assert sorted(by_label) == sorted(order), set(by_label) ^ set(order)
        markers = [by_label[label] for label in order]
    return markers


LAYOUTS = {
    "cmu41": ("open", cmu41, CMU_ORDER,
              "The 41-marker CMU motion-capture set (mocap.cs.cmu.edu; the set AMASS uses for CMU) on the "
              "open body. Suit markers, 9.5 mm off the skin.", True),
    "plugin_gait39": ("open", plugin_gait, PIG_ORDER,
                      "Vicon Plug-in Gait full body (39 markers) on the open body. Suit markers, 9.5 mm off the skin."),
    "testbody_dense": ("test-full", dense, None,
                       "Dense body + hands + face layout for the synthetic test body (hoikit.testbody, size 'full'): "
                       "Plug-in Gait plus 18 body markers, 12 glued markers per hand, 8 on the face."),
    "testbody_small_dense": ("test-small", dense, None,
                             "The testbody_dense markers on the synthetic test body of size 'small'."),
}


def load_body(kind, tmp):
    if kind == "open":
        return hoikit.open_body()
    from hoikit.testbody import write_test_body

    path = Path(tmp) / f"{kind}.npz"
    write_test_body(path, seed=0, size=kind.split("-")[1])
    return hoikit.load_model(path)


def make(name, tmp) -> tuple:
    kind, rules, order, description, *exact = LAYOUTS[name]
    model = load_body(kind, tmp)
    body = Body(model)
    layout = layouts.new(name, model, place(body, rules(body), order, exact=bool(exact), layout=name), description=description)
    return model, layout


# ------------------------------------------------------------------------------------ render

VIEWS = {"front": 0.0, "left": -np.pi / 2, "back": np.pi, "right": np.pi / 2}
SKIN, MARKER = (0.85, 0.7, 0.6, 1.0), (0.9, 0.1, 0.1, 1.0)


@dataclass
class Panel:
    """One body in a render: vertices (V, 3) and markers (M, 3) in model axes, seen from `view`."""
    verts: np.ndarray
    faces: np.ndarray
    points: np.ndarray
    labels: list = None  # drawn next to the markers when given
    colours: list = None  # per marker RGBA; default red
    view: object = "front"  # a VIEWS name, or an angle (rad) about the vertical
    extra_points: np.ndarray = None  # a second set (e.g. the model's markers), drawn small and blue


def render(png, panels, resolution=(1500, 900)):
    """Workbench render of panels side by side (orthographic, left to right) into `png`."""
    import bpy

    bpy.ops.wm.read_homefile(use_empty=True)
    scene = bpy.context.scene
    setup_scene(scene, resolution)
    every = np.concatenate([to_blender(p.verts) for p in panels])
    height_centre = 0.5 * (every[:, 2].min() + every[:, 2].max())
    width = max(max(np.ptp(p.verts[:, 0]), np.ptp(p.verts[:, 2])) for p in panels) * 1.15 + 0.1
    height = max(np.ptp(p.verts[:, 1]) for p in panels)
    for k, panel in enumerate(panels):
        shift = np.array([(k - (len(panels) - 1) / 2) * width, 0, 0])
        own = to_blender(panel.verts)
        centre = 0.5 * (own.min(axis=0) + own.max(axis=0))  # each body centred in its panel,
        centre[2] = height_centre  # on a common floor
        add_panel(scene, panel, centre, shift)
    camera = bpy.data.objects.new("cam", bpy.data.cameras.new("cam"))
    camera.data.type = 'ORTHO'
    # The orthographic scale spans the image's longer side.
    w, h = resolution
    total = len(panels) * width
    camera.data.ortho_scale = 1.06 * (max(total, height * w / h) if w >= h else max(height, total * h / w))
    camera.location = (0, -5, 0)
    camera.rotation_euler = (np.pi / 2, 0, 0)
    scene.collection.objects.link(camera)
    scene.camera = camera
    scene.render.filepath = str(png)
    bpy.ops.render.render(write_still=True)


def to_blender(p):
    p = np.asarray(p, dtype=np.float64)
    return np.stack([p[..., 0], -p[..., 2], p[..., 1]], axis=-1)


def setup_scene(scene, resolution):
    import bpy

    scene.render.engine = 'BLENDER_WORKBENCH'
    scene.render.resolution_x, scene.render.resolution_y = resolution
    scene.render.resolution_percentage = 100
    scene.view_settings.view_transform = 'Standard'
    shading = scene.display.shading
    shading.light, shading.color_type = 'STUDIO', 'OBJECT'
    shading.show_cavity = True
    scene.world = scene.world or bpy.data.worlds.new("World")
    scene.world.color = (0.92, 0.93, 0.95)


def add_panel(scene, panel, centre, shift):
    import bpy
    from mathutils import Euler

    angle = VIEWS[panel.view] if isinstance(panel.view, str) else float(panel.view)
    rot = np.asarray(Euler((0, 0, angle)).to_matrix())
    place = lambda p: (to_blender(p) - centre) @ rot.T + shift  # noqa: E731
    mesh = bpy.data.meshes.new("body")
    mesh.from_pydata(place(panel.verts).tolist(), [], np.asarray(panel.faces).tolist())
    obj = bpy.data.objects.new("body", mesh)
    obj.color = SKIN
    scene.collection.objects.link(obj)
    points = place(panel.points)
    for i, p in enumerate(points.tolist()):
        if not np.isfinite(p).all():
            continue
        add_ball(p, 0.011, panel.colours[i] if panel.colours is not None else MARKER)
        if panel.labels is not None:
            bpy.ops.object.text_add(location=(p[0] + 0.012, p[1] - 0.012, p[2] + 0.006), rotation=(np.pi / 2, 0, 0))
            text = bpy.context.active_object
            text.data.body, text.data.size = panel.labels[i], 0.022
            text.color = (0.05, 0.05, 0.3, 1)
    if panel.extra_points is not None:
        for p in place(panel.extra_points).tolist():
            if np.isfinite(p).all():
                add_ball(p, 0.007, (0.1, 0.3, 0.95, 1))


def add_ball(location, radius, colour):
    import bpy

    bpy.ops.mesh.primitive_uv_sphere_add(radius=radius, location=tuple(location), segments=12, ring_count=6)
    bpy.context.active_object.color = colour


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--render", type=Path, default=None, help="also render each layout into DIR/<name>.png")
    parser.add_argument("--only", nargs="*", default=None, help="layout names (default: all)")
    parser.add_argument("--views", nargs="*", default=["front", "left", "back"], choices=sorted(VIEWS))
    args = parser.parse_args(argv)
    OUT.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        made = {}
        for name in args.only or LAYOUTS:
            model, layout = make(name, tmp)
            layout.save(OUT / f"{name}.json")
            made[name] = (model, layout)
            print(f"{name}: {len(layout.markers)} markers on {model.kind} ({model.num_vertices} vertices)")
        if args.render:
            args.render.mkdir(parents=True, exist_ok=True)
            for name, (model, layout) in made.items():
                points = layout.surface_points(model.v_template, model.faces)
                for view in args.views:
                    png = args.render.resolve() / f"{name}_{view}.png"
                    render(png, [Panel(model.v_template, model.faces, points, layout.labels, view=view)],
                           resolution=(1000, 1400))
                    print("rendered", png)


if __name__ == "__main__":
    main()
