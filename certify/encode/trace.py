"""Models as users write them: an ``nn.Module`` whose ``forward`` is a chain of supported
operations becomes the ``nn.Sequential`` that :func:`certify.export` encodes.

``torch.fx.symbolic_trace`` records ``forward``; each node must take the previous node's
output as its only tensor argument, and be a submodule (itself encodable, or traced in
turn) or one of the functional forms in :data:`FUNCTIONS` / :data:`METHODS`. A
``torch.compile``'d module is unwrapped to its original module (``_orig_mod``).
"""

from __future__ import annotations

import math
import operator
from collections.abc import Callable
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from certify.encode.registry import is_registered
from certify.errors import UnsupportedModuleError
from torch_ratnn import IReLU, Rsig, Rtanh
from torch_ratnn import functional as RF

__all__ = ["as_chain", "FUNCTIONS", "METHODS"]


def _hardtanh(min_val: float = -1.0, max_val: float = 1.0, inplace: bool = False) -> nn.Module:
    return nn.Hardtanh(min_val, max_val)


def _leaky(negative_slope: float = 0.01, inplace: bool = False) -> nn.Module:
    return nn.LeakyReLU(negative_slope)


def _dropout(p: float = 0.5, training: bool = True, inplace: bool = False) -> nn.Module:
    if training and p > 0:
        raise UnsupportedModuleError("F.dropout with training=True is random")
    return nn.Identity()


def _flatten(start_dim: int = 0, end_dim: int = -1) -> nn.Module:
    return nn.Flatten(start_dim, end_dim)


def _plain(cls: type) -> Callable[..., nn.Module]:
    def make(*args: Any, **kwargs: Any) -> nn.Module:
        if args or {k: v for k, v in kwargs.items() if k != "inplace"}:
            raise UnsupportedModuleError(f"extra arguments {args or kwargs}")
        return cls()
    return make


FUNCTIONS: dict[Any, Callable[..., nn.Module]] = {
    torch.tanh: _plain(nn.Tanh), F.tanh: _plain(nn.Tanh),
    torch.sigmoid: _plain(nn.Sigmoid), F.sigmoid: _plain(nn.Sigmoid),
    torch.relu: _plain(nn.ReLU), F.relu: _plain(nn.ReLU), F.relu6: _plain(nn.ReLU6),
    F.hardtanh: _hardtanh, F.leaky_relu: _leaky, F.dropout: _dropout,
    torch.flatten: _flatten,
    RF.rtanh: _plain(Rtanh), RF.rsig: _plain(Rsig), RF.irelu: _plain(IReLU),
}
"""Functional forms in ``forward`` and the modules they stand for."""

METHODS: dict[str, Callable[..., nn.Module]] = {
    "tanh": _plain(nn.Tanh), "sigmoid": _plain(nn.Sigmoid), "relu": _plain(nn.ReLU),
    "flatten": _flatten,
}
"""Tensor methods in ``forward`` (``x.tanh()``) and the modules they stand for."""


def _unwrap(model: nn.Module) -> nn.Module:
    """The original module of a ``torch.compile``'d one."""
    while isinstance(getattr(model, "_orig_mod", None), nn.Module):
        model = model._orig_mod
    return model


def as_chain(model: nn.Module, root: str = "model") -> nn.Module:
    """``model`` as nested ``nn.Sequential``s of registered modules: itself if registered,
    each child converted for an ``nn.Sequential``, else its traced ``forward``. Raises
    :class:`UnsupportedModuleError` naming the first node that is not a chain step."""
    model = _unwrap(model)
    if type(model) is nn.Sequential:
        return nn.Sequential(*[as_chain(c, f"{root}[{i}]") for i, c in enumerate(model)])
    builtin = type(model).__module__.startswith("torch.")
    if is_registered(type(model)) or builtin or type(model).forward is nn.Module.forward:
        return model  # a built-in without an encoding is reported by export itself
    return _trace(model, root)


class _Tracer(torch.fx.Tracer):
    """Records registered modules (e.g. torch_ratnn's units) as single steps."""

    def is_leaf_module(self, m: nn.Module, qualname: str) -> bool:
        return is_registered(type(m)) or super().is_leaf_module(m, qualname)


def _trace(model: nn.Module, root: str) -> nn.Sequential:
    name = type(model).__qualname__
    try:
        graph = _Tracer(autowrap_modules=(math, RF)).trace(model)
    except Exception as err:  # noqa: BLE001 - any tracing failure is reported the same way
        raise UnsupportedModuleError(
            f"{root} ({name}) has no registered encoding and its forward could not be traced "
            f"by torch.fx ({type(err).__name__}: {err}); write it as an nn.Sequential or "
            "register an encoding with certify.register_encoding") from None
    steps: list[nn.Module] = []
    previous = None
    for node in graph.nodes:
        where = f"{root} ({name}), node {node.name!r} of forward"
        if node.op == "placeholder":
            if previous is not None:
                raise UnsupportedModuleError(f"{where}: forward takes more than one input")
            previous = node
            continue
        if node.op == "output":
            if node.args[0] is not previous:
                raise UnsupportedModuleError(f"{where}: the output is not the last step")
            break
        tensors = [a for a in (*node.args, *node.kwargs.values()) if isinstance(a, torch.fx.Node)]
        if node.op == "get_attr" or len(tensors) != 1 or node.args[:1] != (previous,):
            raise UnsupportedModuleError(
                f"{where} ({_target(node)}) is not a step of a chain (each step must take the "
                "previous step's output as its only tensor input); export encodes "
                "compositions of supported modules")
        steps.append(_step(node, model, where, f"{root}.{node.target}"))
        previous = node
    return nn.Sequential(*steps)


def _target(node: torch.fx.Node) -> str:
    t = node.target
    return t if isinstance(t, str) else getattr(t, "__qualname__", repr(t))


def _step(node: torch.fx.Node, model: nn.Module, where: str, path: str) -> nn.Module:
    args, kwargs = node.args[1:], dict(node.kwargs)
    try:
        if node.op == "call_module":
            return as_chain(model.get_submodule(node.target), path)
        if node.op == "call_function" and node.target in FUNCTIONS:
            return FUNCTIONS[node.target](*args, **kwargs)
        if node.op == "call_method" and node.target in METHODS:
            return METHODS[node.target](*args, **kwargs)
    except UnsupportedModuleError as err:
        if node.op == "call_module":
            raise
        raise UnsupportedModuleError(f"{where} ({_target(node)}): {err}") from None
    hint = " (residual connections are not chains)" if node.target in (
        operator.add, torch.add) else ""
    raise UnsupportedModuleError(
        f"{where} ({_target(node)}) has no semi-algebraic encoding{hint}; supported functions: "
        f"{', '.join(sorted({_target_name(f) for f in FUNCTIONS}))}; methods: "
        f"{', '.join(sorted(METHODS))}")


def _target_name(f: Any) -> str:
    mod = getattr(f, "__module__", "") or ""
    short = {"torch.nn.functional": "F", "torch": "torch"}.get(mod, mod.split(".")[-1])
    return f"{short}.{f.__name__}"
