"""Rigid objects from their markers: the Python face of ``hoikit_fit::rigid`` (docs/api.md).

``fit_rigid(markers)`` fits one rotation and translation per frame with ``markers[f, m] ≈
R[f] @ reference[m] + t[f]``: weighted Kabsch on the frame's visible markers (at least 3), the
reference either given (marker places on the object's mesh) or estimated from the marker
constellation (Procrustes mean of the frames that see every marker). Frames with fewer than 3
usable markers are bridged by slerp / linear interpolation and flagged.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import _native

BRIDGED = _native.RIGID_BRIDGED  # too few markers: interpolated between fitted neighbours
HELD = _native.RIGID_HELD  # before the first / after the last fitted frame: nearest pose held
OUTLIERS = _native.RIGID_OUTLIERS  # markers beyond outlier_distance were left out of the fit
DEGENERATE = _native.RIGID_DEGENERATE  # the visible markers were collinear (treated as a gap)


@dataclass(frozen=True)
class RigidFit:
    """One object's motion. Arrays are float32 unless noted; lengths in the markers' units."""
    rotations: np.ndarray  # (F, 3, 3)
    translations: np.ndarray  # (F, 3)
    rms: np.ndarray  # (F,) over the markers the fit used; NaN where none is visible
    flags: np.ndarray  # (F,) uint8 bit set of BRIDGED, HELD, OUTLIERS, DEGENERATE
    residuals: np.ndarray  # (F, M) distance of each visible marker from its fitted place, NaN if missing
    used: np.ndarray  # (F,) uint8 markers in each frame's own fit (0 when bridged or held)
    reference: np.ndarray  # (M, 3) the reference shape used

    @property
    def fitted(self) -> np.ndarray:
        """(F,) bool: frames fitted from their own markers (not bridged or held)."""
        return (self.flags & (BRIDGED | HELD)) == 0


def fit_rigid(markers, reference=None, weights=None, *, outlier_distance: float | None = None,
              axes: tuple[int, int, int] | None = None) -> RigidFit:
    """Fit a rigid motion to markers (F, M, 3), NaN (or inf) where missing.

    reference: (M, 3) marker places in object coordinates, or None to estimate them.
    weights: (M,) ≥ 0 per marker. outlier_distance: leave out, worst first while more than 3
    remain, markers farther than this from their fitted place (same units as markers).
    axes: (origin, +Y point, +Z point) marker indices giving an estimated reference its axes,
    as ART stores 6-DOF bodies (see ``art_bodies``). Raises ValueError on bad input.
    """
    markers = np.ascontiguousarray(markers, dtype=np.float32)
    as_f32 = lambda a: None if a is None else np.ascontiguousarray(a, dtype=np.float32)  # noqa: E731
    out = _native.fit_rigid(markers, as_f32(reference), as_f32(weights),
                            None if outlier_distance is None else float(outlier_distance),
                            None if axes is None else tuple(int(i) for i in axes))
    return RigidFit(**out)


def art_bodies(labels) -> dict[str, tuple[int, int, int]]:
    """ART 6-DOF bodies among labels: name → indices of (NAME, NAMEY, NAMEZ) (origin, +Y, +Z).

    ART's C3D export stores each tracked body as its origin plus a point on its Y and on its Z
    axis (``Tools:TOOL1``, ``Tools:TOOL1Y``, ``Tools:TOOL1Z``). Subject prefixes and case are ignored.
    """
    index = {_bare(label): i for i, label in enumerate(labels)}
    return {labels[i].rsplit(":", 1)[-1]: (i, index[f"{name}y"], index[f"{name}z"])
            for name, i in index.items() if f"{name}y" in index and f"{name}z" in index}


def select_markers(labels, subjects=None, *, subject: str | None = None, names=None,
                   art_body: str | None = None, source: str = "markers") -> tuple[list[int], tuple | None]:
    """Indices of one object's markers among a capture's labels, and its ART axes (or None).

    Pick by ``subject`` (the C3D subject prefix), by explicit ``names`` or by ``art_body``
    (NAME → NAME, NAMEY, NAMEZ). Errors name ``source`` and list what there is to choose from.
    """
    bare = [_bare(label) for label in labels]
    subjects = list(subjects) if subjects is not None else [""] * len(labels)
    if art_body is not None:
        bodies = {_bare(name): ids for name, ids in art_bodies(labels).items()}
        if _bare(art_body) not in bodies:
            raise ValueError(f"{source}: no ART body '{art_body}' (a NAME, NAMEY, NAMEZ triple); "
                             f"found {sorted(art_bodies(labels)) or 'none'}")
        ids = bodies[_bare(art_body)]
        return list(ids), (0, 1, 2)
    chosen = list(range(len(labels)))
    if subject is not None:
        chosen = [i for i in chosen if subjects[i].lower() == subject.lower()]
        if not chosen:
            raise ValueError(f"{source}: no subject '{subject}'; subjects are {sorted(set(filter(None, subjects)))}")
    if names:
        wanted = [_bare(n) for n in names]
        missing = [n for n, w in zip(names, wanted) if w not in [bare[i] for i in chosen]]
        if missing:
            raise ValueError(f"{source}: no marker {', '.join(missing)}")
        chosen = [next(i for i in chosen if bare[i] == w) for w in wanted]
    if len(chosen) < 3:
        raise ValueError(f"{source}: a rigid object needs at least 3 markers, {len(chosen)} selected")
    triples = art_bodies([labels[i] for i in chosen])
    if len(triples) > 1 and not names:
        raise ValueError(f"{source}: the selection holds {len(triples)} ART bodies ({', '.join(sorted(triples))}): "
                         "choose one (art_body / --art-body)")
    axes = next(iter(triples.values())) if len(triples) == 1 and len(chosen) == 3 else None
    return chosen, axes


def _bare(label: str) -> str:
    return label.rsplit(":", 1)[-1].strip().lower()


def residual_stats_mm(residuals_m) -> dict:
    """``median``, ``p95``, ``max`` (mm) of finite residuals given in metres; None when there are none."""
    r = np.asarray(residuals_m, dtype=np.float64).ravel()
    r = r[np.isfinite(r)] * 1000.0
    if r.size == 0:
        return {"median": None, "p95": None, "max": None, "count": 0}
    return {"median": float(np.median(r)), "p95": float(np.percentile(r, 95)), "max": float(r.max()),
            "count": int(r.size)}


FLAG_NAMES = {BRIDGED: "bridged", HELD: "held", OUTLIERS: "outliers", DEGENERATE: "degenerate"}


def flag_counts(flags, names) -> dict:
    """``{"count": frames with any flag, "frames": their indices, <name>: frames with that flag}``."""
    flags = np.asarray(flags)
    out = {"count": int(np.count_nonzero(flags)), "frames": np.flatnonzero(flags).tolist()}
    out.update({name: int(np.count_nonzero(flags & bit)) for bit, name in names.items()})
    return out


def fit_report(fit: RigidFit, labels, *, rate: float, seconds: float, source: str, **extra) -> dict:
    """The ``fit-object`` report: frames, speed, residual statistics in mm, flagged frames."""
    frames = len(fit.rms)
    visible = np.isfinite(fit.residuals).sum(axis=1)
    report = {
        "kind": "rigid", "file": str(source), **extra, "labels": list(labels), "frames": frames,
        "rate": float(rate), "seconds": seconds, "frames_per_second": frames / seconds if seconds > 0 else None,
        "frames_fitted": int(fit.fitted.sum()), "frames_with_3_markers": int((visible >= 3).sum()),
        "residual_mm": {
            "overall": residual_stats_mm(fit.residuals),
            "frame_rms": residual_stats_mm(fit.rms[fit.fitted]),
            "per_marker": {label: residual_stats_mm(fit.residuals[:, k]) for k, label in enumerate(labels)},
        },
        "frames_flagged": flag_counts(fit.flags, FLAG_NAMES),
    }
    return report
