"""Input checks shared by every memory model: bad input gets an error that names it."""
from __future__ import annotations

import math

import torch
from torch import Tensor

__all__ = ["check_segment"]

_NON_FINITE = "{} got a non-finite observation (NaN or inf)"


def check_segment(name: str, x: Tensor, input_size: int, start: Tensor | None, dtype: torch.dtype | None = None) -> Tensor:
    """Check a call ``memory(x, state, start)``'s x (B, T, F) and start (B, T) bool; return
    start, all False when None. ``name`` (the model's) begins every message; ``dtype`` is the
    model's parameter dtype, which x must match."""
    if not isinstance(x, Tensor) or x.dim() != 3:
        got = tuple(x.shape) if isinstance(x, Tensor) else type(x).__name__
        raise ValueError(f"{name} expects x of shape (B, T, F); got {got}")
    if not x.is_floating_point():
        raise TypeError(f"{name} expects floating-point observations; got dtype {x.dtype}")
    if dtype is not None and x.dtype != dtype:
        raise TypeError(f"{name}'s parameters are {dtype} but x is {x.dtype}; cast one to the other")
    B, T, F = x.shape
    if F != input_size:
        raise ValueError(f"{name} was built for {input_size} features; x has {F} (shape {tuple(x.shape)})")
    if T < 1:
        raise ValueError(f"{name} needs at least one step (T >= 1)")
    if torch.compiler.is_compiling():  # a compiled graph cannot read a tensor back: it asserts
        torch._assert_async(torch.isfinite(x.sum()) | torch.isfinite(x).all(), _NON_FINITE.format(name))
    elif not _all_finite(x):
        raise ValueError(_NON_FINITE.format(name))
    if start is None:
        return torch.zeros(B, T, dtype=torch.bool, device=x.device)
    if not isinstance(start, Tensor) or start.shape != (B, T) or start.dtype != torch.bool:
        got = f"{tuple(start.shape)} {start.dtype}" if isinstance(start, Tensor) else type(start).__name__
        raise ValueError(f"start must be a (B, T) = {(B, T)} bool tensor; got {got}")
    return start


def _all_finite(x: Tensor) -> bool:
    """Whether every element of x is finite. A NaN or an infinity anywhere makes the sum NaN
    or infinite, so a finite sum settles it in one pass; only a sum that overflowed from
    finite elements needs the element-wise test. The sum is tested as a Python float: on a
    0-dim tensor, torch.isfinite costs several times the sum itself."""
    return math.isfinite(x.sum().item()) or bool(torch.isfinite(x).all())
