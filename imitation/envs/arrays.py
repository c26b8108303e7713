"""The array namespace the env math is written against: numpy for numpy arrays, torch for torch
tensors (the warp backend's, on its device), so that each formula of the features and the
reward has one home whichever backend runs it.

numpy 2 and torch share the names the math uses (``cos``, ``sin``, ``arctan2``, ``sqrt``,
``exp``, ``abs``, ``where``, ``einsum``, ``sum(x, axis=)``, ``concatenate``, ``stack``, and
``x.clip(min=)``); what differs is where a new array lives: ``empty``/``zeros`` here make one
of the dtype and device of an existing array, and how one changes dtype (``float64``).
Importing this module imports no torch.
"""
from __future__ import annotations

import numpy as np


def namespace(x):
    """numpy, or torch for a torch tensor (imported only then)."""
    if type(x).__module__.startswith("torch"):
        import torch
        return torch
    return np


def empty(shape: tuple, like):
    """An uninitialised array of ``shape`` with the dtype and on the device of ``like``."""
    return namespace(like).empty(shape, dtype=like.dtype, device=like.device)


def zeros(shape: tuple, like):
    """Zeros of ``shape`` with the dtype and on the device of ``like``."""
    return namespace(like).zeros(shape, dtype=like.dtype, device=like.device)


def copy(x):
    """A copy of ``x`` in its own namespace."""
    return x.copy() if namespace(x) is np else x.clone()


def constant(values, like):
    """``values`` (a list or numpy array) as an array of ``like``'s namespace, dtype and device."""
    xp = namespace(like)
    if xp is np:
        return np.asarray(values, dtype=like.dtype)
    return xp.as_tensor(np.asarray(values), dtype=like.dtype, device=like.device)


def float64(x):
    """``x`` (flags, integers) as float64 in its own namespace and on its device."""
    return x.astype(np.float64) if namespace(x) is np else x.double()
