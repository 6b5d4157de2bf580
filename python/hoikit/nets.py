"""The thesis' networks on the native side (candle), loaded from the official checkpoints.

``load(kind, path)`` reads a PyTorch checkpoint (``torch.save(state_dict)``: the ZIP format of
torch ≥ 1.6 or the legacy stream of torch ≤ 1.5) or a safetensors file, checks every key and
shape against the network (official-models.md Appendix A) and returns a network whose
``forward(x)`` takes the batch of input vectors the official module's ``forward`` takes, in eval
mode, and returns its outputs under the official names:

=============  ===========  ====================================================
kind           input width  outputs (rows = batch × frames)
=============  ===========  ====================================================
``grip_cnet``  4830         ``pose`` (2B, 180), ``int_field`` (2B, 198)
``grip_rnet``  1890         ``pose`` (B, 180), ``int_field`` (B, 198)
``grip_anet``  1162         ``pose`` (6B, 24), ``int_field`` (6B, 198), ``xyz`` (6B, 594)
=============  ===========  ====================================================

Loading never runs code from the file: pickles go through hoikit's own VM, which knows only
tensors, storages and plain containers. A bad file raises ``CheckpointError`` (a ValueError)
with a one-line message naming the file and what is missing, unexpected or mis-shaped.
"""
from __future__ import annotations

import numpy as np

from . import _native
from . import rotations

CheckpointError = _native.CheckpointError
KINDS = ("grip_cnet", "grip_rnet", "grip_anet")


class Net:
    """A loaded network (``kind``, ``input_size``, ``forward``)."""

    def __init__(self, native):
        self._n = native

    @property
    def kind(self) -> str:
        return self._n.kind

    @property
    def input_size(self) -> int:
        return self._n.input_size

    def forward(self, x) -> dict:
        """``x`` (B, input_size) → {output name: float32 array}."""
        x = np.ascontiguousarray(x, dtype=np.float32)
        if x.ndim != 2 or x.shape[1] != self.input_size:
            raise ValueError(f"{self.kind}: the input must have shape (B, {self.input_size}), got {x.shape}")
        return dict(self._n.forward(x))

    def __repr__(self) -> str:
        return f"<hoikit.nets.Net {self.kind}, input {self.input_size}>"


def load(kind: str, path) -> Net:
    """The network ``kind`` (one of ``KINDS``) with the weights of the checkpoint at ``path``."""
    if kind not in KINDS:
        raise ValueError(f"unknown network '{kind}' (one of {', '.join(KINDS)})")
    return Net(_native.nets_load(kind, str(path)))


def rot6d_to_matrix(d6, convention: str = "row") -> np.ndarray:
    """(…, 6) → (…, 3, 3): ``row`` = GOAL/GRIP (pytorch3d, the first two rows), ``column`` =
    GrabNet (the first two columns, row-interleaved), official-models.md §1.4."""
    names = {"row": "row", "column": "col", "col": "col"}
    if convention not in names:
        raise ValueError(f"unknown 6D convention '{convention}' (row, column)")
    return rotations.rot6d_to_matrix(np.asarray(d6, np.float32), names[convention])
