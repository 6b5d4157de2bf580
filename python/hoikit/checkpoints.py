"""The licensed files the neural features need, and what a user's checkpoints folder holds
(GRIP's, GrabNet's and GOAL's).

The networks' weights and their constant files are under the authors' non-commercial licences:
hoikit cannot ship or download them. A user downloads them from the project websites and puts
them in one folder (the add-on preference *Checkpoints folder*, or ``hoikit checkpoints DIR``).
Files are found in that folder or in the sub-folder the official repositories keep them in
(``snapshots/``, ``consts/``). A network is *verified* when every key and shape matches
(``hoikit.nets.load``); a constant file when its md5 is the official one
(official-models.md §5.1). Nothing in a checkpoint is ever run.

The official BPS bases (GRIP's ``data/bps.pt``) are not needed: hoikit makes them itself, bit
for bit (``hoikit.nets.bps_hemisphere``).
"""
from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

GRIP_SITE = "https://grip.is.tue.mpg.de"
GRABNET_SITE = "https://grab.is.tue.mpg.de"
GOAL_SITE = "https://goal.is.tue.mpg.de"
SITES = {"GRIP": GRIP_SITE, "GrabNet": GRABNET_SITE, "GOAL": GOAL_SITE}

# (file, what it is, needed by ("+" between features sharing it), md5 or the network kind that verifies it)
NETWORKS = (
    ("cnet.pt", "GRIP CNet: hand motion from body and object motion", "GRIP", "grip_cnet"),
    ("rnet.pt", "GRIP RNet: refines the hands near the object", "GRIP", "grip_rnet"),
    ("anet.pt", "GRIP ANet: denoises the arms", "GRIP", "grip_anet"),
    ("coarsenet.pt", "GrabNet CoarseNet: grasps from latent draws", "GrabNet", "grabnet_coarsenet"),
    ("refinenet.pt", "GrabNet RefineNet: refines them", "GrabNet", "grabnet_refinenet"),
    ("gnet.pt", "GOAL GNet: a whole-body grasp of the object", "GOAL", "goal_gnet"),
    ("mnet.pt", "GOAL MNet: the motion towards it", "GOAL", "goal_mnet"),
)
CONSTANTS = (
    ("verts_ids_0512.npy", "the 400 sampled SMPL-X vertices (99 on each hand)", "GRIP+GOAL", "2df326d9a8880841dbbb30426f6ab758"),
    ("rhand_smplx_ids.npy", "right MANO vertex → SMPL-X vertex", "GRIP+GOAL", "e516bc898ec1b4400faf0e7f513149e0"),
    ("lhand_smplx_ids.npy", "left MANO vertex → SMPL-X vertex", "GRIP", "366778e0980168618ee10ed31f555431"),
    ("bps.npz", "GrabNet's 4096-point object basis (not reproducible from a seed)", "GrabNet",
     "4637aad21960916fbdc1711cf0b6382f"),
)
SUBFOLDERS = ("", "snapshots", "consts", "data", "models", "grabnet/models", "grabnet/configs", "configs")


@dataclass
class Item:
    name: str
    what: str
    needed_by: str
    status: str  # "verified", "missing" or "wrong"
    path: str | None = None
    detail: str = ""

    def to_dict(self) -> dict:
        return dict(self.__dict__)

    def needed_for(self, feature: str) -> bool:
        return feature in self.needed_by.split("+")

    @property
    def site(self) -> str:
        return SITES[self.needed_by.split("+")[0]]


def _find(folder: Path, name: str) -> Path | None:
    for sub in SUBFOLDERS:
        p = folder / sub / name
        if p.is_file():
            return p
    return None


def _md5(path: Path) -> str:
    h = hashlib.md5()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _check_network(path: Path, kind: str) -> tuple[str, str]:
    from . import nets

    try:
        nets.load(kind, path)
    except nets.CheckpointError as e:
        return "wrong", str(e)
    return "verified", "every key and shape matches"


def _check_constant(path: Path, md5: str) -> tuple[str, str]:
    got = _md5(path)
    if got != md5:
        return "wrong", f"md5 {got}, the official file's is {md5}"
    return "verified", "md5 matches"


def survey(folder) -> list[Item]:
    """Every file the neural features need: found and verified, missing, or wrong (and why)."""
    folder = Path(folder).expanduser()
    if not folder.is_dir():
        raise FileNotFoundError(f"{folder}: no such folder")
    items = []
    for table, check in ((NETWORKS, _check_network), (CONSTANTS, _check_constant)):
        for name, what, needed_by, key in table:
            path = _find(folder, name)
            if path is None:
                site = SITES[needed_by.split("+")[0]]
                items.append(Item(name, what, needed_by, "missing", detail=f"download it from {site} and put it in {folder}"))
                continue
            status, detail = check(path, key)
            items.append(Item(name, what, needed_by, status, str(path), detail))
    return items


def of_feature(items: list[Item], feature: str) -> list[Item]:
    return [i for i in items if i.needed_for(feature)]


def ready(items: list[Item], feature: str = "GRIP") -> bool:
    return all(i.status == "verified" for i in of_feature(items, feature))


def missing_message(items: list[Item], feature: str = "GRIP") -> str:
    """One line for a disabled operator: which files to put where."""
    bad = [i for i in of_feature(items, feature) if i.status != "verified"]
    if not bad:
        return f"{feature}: all files verified"
    return f"{feature} needs " + ", ".join(f"{i.name} ({i.status})" for i in bad) + f" from {SITES[feature]}"


def verified_items(folder, feature: str, verify_md5: bool = True, error=ValueError) -> dict:
    """``feature``'s files in ``folder`` by name, or ``error`` (a ValueError) naming what is missing
    or wrong. ``verify_md5=False`` accepts constant files other than the official ones (tests); a
    network must always match."""
    items = {i.name: i for i in of_feature(survey(folder), feature)}
    bad = [i for i in items.values() if i.status == "missing" or (i.status == "wrong" and
                                                                   (i.name.endswith(".pt") or verify_md5))]
    if bad:
        raise error(f"{folder}: " + missing_message(bad, feature))
    return items


def vertex_ids(items: dict, name: str):
    """A verified vertex-list file (``verts_ids_0512.npy``, ``rhand_smplx_ids.npy``, …) as int64."""
    import numpy as np

    return np.load(items[name].path, allow_pickle=False).astype(np.int64).ravel()
