"""TorchScript of the policy's no-grad kernels, compiled once per process, with an eager fallback.

A mission alone is a few hundred tiny tensor operations (the encoder's layers, the decoder's
steps) whose Python-side dispatch, not arithmetic, dominates. TorchScript runs the same aten
operations in the same order in its own interpreter, so the results are the same, without
Python's per-operation overhead (attribute and dict look-ups, argument parsing, index
expressions). The kernels are plain functions of tensors (:func:`rf_sb3.policy.fast_decode.decode_steps`,
:func:`rf_sb3.policy.encoder_inference.dense_inference_layers`); where TorchScript is unavailable (e.g. no
source files in a frozen install) the function itself runs, with the same results.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from typing import Any

_SCRIPTED: dict[Callable[..., Any], Callable[..., Any]] = {}


def scripted(fn: Callable[..., Any]) -> Callable[..., Any]:
    """``torch.jit.script(fn)``, compiled at the first call and cached; ``fn`` itself if that fails.

    :param fn: a TorchScript-able function of tensors
    """
    kernel = _SCRIPTED.get(fn)
    if kernel is None:
        import torch as th

        try:
            kernel = th.jit.script(fn)
        except Exception as err:  # no source, an unsupported build: eager, same results
            warnings.warn(f"TorchScript of {fn.__name__} failed ({err}); running it eagerly", stacklevel=2)
            kernel = fn
        _SCRIPTED[fn] = kernel
    return kernel
