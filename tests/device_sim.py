"""A second device for a CPU-only CI: tensors that say they live on ``meta`` but hold real CPU data.

Device bugs (a CPU tensor meeting a GPU tensor in one op) cannot happen on a machine with one device, so a CPU CI
never sees them. Inside :class:`SimulatedDevice`, moving a tensor to ``meta`` (``.to("meta")``, a factory with
``device="meta"``, a module's ``.to("meta")``) gives a :class:`OnSim` tensor that computes on its real CPU data and
reports ``meta`` as its device; ``.cpu()`` gives the plain tensor back. An op that mixes an OnSim tensor with a plain
CPU tensor (other than a 0-d scalar, which PyTorch allows across devices) raises the error CUDA raises: "Expected
all tensors to be on the same device". Code that keeps every tensor on its input's device runs as on the CPU.
"""

from __future__ import annotations

from typing import Any

import torch
from torch.overrides import TorchFunctionMode
from torch.utils._python_dispatch import TorchDispatchMode
from torch.utils._pytree import tree_flatten, tree_map

SIM = torch.device("meta")


class OnSim(torch.Tensor):
    """A tensor on the simulated device: its data is ``elem``, a CPU tensor."""

    elem: torch.Tensor

    @staticmethod
    def __new__(cls, elem: torch.Tensor) -> "OnSim":
        r = torch.Tensor._make_wrapper_subclass(cls, elem.size(), strides=elem.stride(),
                                                storage_offset=elem.storage_offset(), dtype=elem.dtype,
                                                layout=elem.layout, device=SIM, requires_grad=elem.requires_grad)
        r.elem = elem
        return r

    def __repr__(self) -> str:  # noqa: D105
        return f"OnSim({self.elem!r})"

    __torch_function__ = torch._C._disabled_torch_function_impl

    @classmethod
    def __torch_dispatch__(cls, func: Any, types: Any, args: tuple = (), kwargs: dict | None = None) -> Any:
        with _Dispatch():  # an OnSim tensor used outside the mode still computes as on its device
            return func(*args, **(kwargs or {}))


def _is_sim_device(d: Any) -> bool:
    return d is not None and torch.device(d).type == "meta"


class SimulatedDevice:
    """Run code with ``meta`` standing for a second device (see the module docstring)."""

    def __enter__(self) -> "SimulatedDevice":
        self._modes = [_Dispatch(), _Functions()]
        for m in self._modes:
            m.__enter__()
        return self

    def __exit__(self, *exc: Any) -> None:
        for m in reversed(self._modes):
            m.__exit__(*exc)


class _Functions(TorchFunctionMode):
    """Tensors made from data (torch.tensor, as_tensor, new_tensor) skip the dispatcher's Python key, so they are made
    on the CPU here and then moved to the simulated device."""

    MAKERS = (torch.tensor, torch.as_tensor, torch.asarray, torch.Tensor.new_tensor)

    def __torch_function__(self, func: Any, types: Any, args: tuple = (), kwargs: dict | None = None) -> Any:
        kwargs = dict(kwargs or {})
        if func is torch.Tensor.tolist and isinstance(args[0], OnSim):  # as .tolist() of a CUDA tensor: a host copy
            return args[0].elem.tolist()
        if func in self.MAKERS and _is_sim_device(kwargs.get("device")):
            kwargs["device"] = torch.device("cpu")
            return func(*args, **kwargs).to(SIM)
        return func(*args, **kwargs)


class _Dispatch(TorchDispatchMode):
    """Every aten op: OnSim tensors compute on their CPU data; mixing them with CPU tensors fails as on CUDA."""

    def __torch_dispatch__(self, func: Any, types: Any, args: tuple = (), kwargs: dict | None = None) -> Any:
        kwargs = dict(kwargs or {})
        leaves, _ = tree_flatten((args, kwargs))
        sims = [x for x in leaves if isinstance(x, OnSim)]
        plain = [x for x in leaves if isinstance(x, torch.Tensor) and not isinstance(x, OnSim) and x.dim() > 0]
        to_sim = _is_sim_device(kwargs.get("device"))
        if to_sim:
            kwargs["device"] = torch.device("cpu")
        if func is torch.ops.aten._to_copy.default and "device" in kwargs and not to_sim:
            return func(*tree_map(_unwrap, args), **kwargs)  # to the CPU: the plain tensor
        if sims and plain and not to_sim:
            raise RuntimeError("Expected all tensors to be on the same device, but found at least two devices, "
                               f"meta (simulated) and cpu! (in {func})")
        by_elem = {id(x.elem): x for x in sims}
        out = func(*tree_map(_unwrap, args), **tree_map(_unwrap, kwargs))
        if not (sims or to_sim):
            return out
        return tree_map(lambda x: _rewrap(x, by_elem), out)


def _rewrap(x: Any, by_elem: dict[int, OnSim]) -> Any:
    """An op's output on the simulated device: the input itself for an in-place op, else a new OnSim."""
    if not isinstance(x, torch.Tensor):
        return x
    same = by_elem.get(id(x))
    return same if same is not None else OnSim(x)


def _unwrap(x: Any) -> Any:
    return x.elem if isinstance(x, OnSim) else x
