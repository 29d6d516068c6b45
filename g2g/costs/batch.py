"""GraspBatch (what a cost's descriptor is computed from) and helpers for descriptor dicts.

A *descriptor* is a ``dict[str, Tensor]`` whose every tensor has the number of grasps as its leading
dimension (variable-size things are padded). It is computed once per grasp set and cached; minibatches
are cut from it with :func:`index_descriptor`. The optional key ``"valid"`` ((B,) bool) flags grasps
whose descriptor is unusable (no contacts, degenerate hull); costs give such pairs a documented cost
and :class:`g2g.ot.OTPlanner` counts them.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, is_dataclass, replace
from typing import Any, Sequence

import torch

Descriptor = dict[str, torch.Tensor]

__all__ = ["GraspBatch", "Descriptor", "index_descriptor", "concat_descriptors", "descriptor_to",
           "descriptor_len", "pad_stack"]


@dataclass
class GraspBatch:
    """B grasps of one hand on one object, plus whatever is already known about them.

    Only the fields a cost needs must be set (``pose`` needs ``g``; ``euclidean`` needs ``latent`` or
    ``g``; ``contact`` / ``gwh`` need ``contacts`` or ``contact_points`` (+ normals for gwh), or
    ``hand`` + ``obj`` + ``g`` to find them; ``jacobian`` needs ``manipulability``, or ``hand`` + ``obj``
    + ``g``). Precomputed values win over computing; they are used as given (their threshold, etc.).
    """

    hand: Any = None
    """HandModel (g2g.hands) the grasps are for."""
    obj: Any = None
    """GraspObject (g2g.objects) that is grasped."""
    g: torch.Tensor | None = None
    """(B, param_dim) grasp parameters [t, r6, q] of the palm frame in the object frame."""
    latent: torch.Tensor | None = None
    """(B, Z) latent codes of the grasps (e.g. VAE means), if known."""
    contact_points: torch.Tensor | Sequence[torch.Tensor] | None = None
    """Contacts on the object: (B, C, 3) padded (with contact_mask) or a list of B (k_i, 3) tensors."""
    contact_normals: torch.Tensor | Sequence[torch.Tensor] | None = None
    """Outward object normals at contact_points, same layout."""
    contact_mask: torch.Tensor | None = None
    """(B, C) bool, True for real contacts, when contact_points is padded."""
    hulls: Sequence[Any] | None = None
    """Per-grasp wrench hulls (objects with A (F, D), b (F,) and 'degenerate'), matching the gwh cost's dims."""
    manipulability: torch.Tensor | None = None
    """(B, 6) Jacobian manipulability descriptors m = max_j |J_j|."""
    contacts: Any = None
    """g2g.grasp.contacts.GraspContacts of these grasps, if already computed (used as they are)."""

    def __len__(self) -> int:
        for name in ("g", "latent", "manipulability", "contact_points", "contact_mask", "hulls"):
            v = getattr(self, name)
            if v is not None:
                return len(v)
        if self.contacts is not None:
            return int(self.contacts.mask.shape[0])
        raise ValueError("GraspBatch has no per-grasp field set (g, latent, contacts, hulls or manipulability)")

    def subset(self, idx: torch.Tensor | Sequence[int] | slice) -> "GraspBatch":
        """The batch restricted to grasps ``idx`` (per-grasp fields indexed, shared fields kept)."""
        if isinstance(idx, slice):
            ids = list(range(len(self)))[idx]
        else:
            ids = torch.as_tensor(idx).reshape(-1).tolist()
        out = {}
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name in ("hand", "obj") or v is None:
                continue
            if f.name == "contacts":
                out[f.name] = _subset_contacts(v, ids)
            elif isinstance(v, torch.Tensor):
                out[f.name] = v[torch.as_tensor(ids, dtype=torch.long, device=v.device)]
            else:
                out[f.name] = [v[k] for k in ids]
        return replace(self, **out)

    def contact_list(self) -> list[tuple[torch.Tensor, torch.Tensor | None]] | None:
        """Per-grasp (points (k, 3), normals (k, 3) or None) from the precomputed contact fields, or None."""
        if self.contact_points is None:
            return None
        pts, nrm, mask = self.contact_points, self.contact_normals, self.contact_mask
        out = []
        for k in range(len(pts)):
            p = pts[k]
            n = nrm[k] if nrm is not None else None
            if mask is not None:
                m = mask[k].bool()
                p = p[m]
                n = n[m] if n is not None else None
            out.append((p, n))
        return out


def _subset_contacts(c: Any, ids: list[int]) -> Any:
    """Rows ``ids`` of a GraspContacts (per-grasp fields; object samples shared)."""
    if not is_dataclass(c):
        raise TypeError(f"cannot take a subset of contacts of type {type(c).__name__}")
    shared = {"object_points", "object_normals"}
    upd = {}
    for f in fields(c):
        v = getattr(c, f.name)
        if f.name not in shared and isinstance(v, torch.Tensor):
            upd[f.name] = v[torch.as_tensor(ids, dtype=torch.long, device=v.device)]
    return replace(c, **upd)


def descriptor_len(desc: Descriptor) -> int:
    """Number of grasps in a descriptor dict."""
    for v in desc.values():
        return int(v.shape[0])
    raise ValueError("empty descriptor")


def index_descriptor(desc: Descriptor, idx: torch.Tensor | Sequence[int] | slice) -> Descriptor:
    """Rows ``idx`` of every tensor of a descriptor (the minibatch of a cached descriptor)."""
    if isinstance(idx, slice):
        return {k: v[idx] for k, v in desc.items()}
    out = {}
    for k, v in desc.items():
        out[k] = v[torch.as_tensor(idx, dtype=torch.long).to(v.device)]
    return out


def descriptor_to(desc: Descriptor, device: torch.device | str | None = None, dtype: torch.dtype | None = None) -> Descriptor:
    """Move a descriptor to a device; ``dtype`` applies to floating tensors only."""
    out = {}
    for k, v in desc.items():
        out[k] = v.to(device=device, dtype=dtype if (dtype is not None and v.is_floating_point()) else None)
    return out


def pad_stack(tensors: Sequence[torch.Tensor], length: int | None = None) -> torch.Tensor:
    """Stack tensors differing in their first dim by repeating each one's last row ("edge" padding).

    Edge padding is neutral for the descriptors here: a repeated halfspace or point changes no
    membership and no nearest distance. Empty tensors cannot be edge-padded and become zeros.
    """
    length = max(int(t.shape[0]) for t in tensors) if length is None else length
    rows = []
    for t in tensors:
        n = int(t.shape[0])
        if n == length:
            rows.append(t)
        elif n == 0:
            rows.append(t.new_zeros((length,) + tuple(t.shape[1:])))
        else:
            rows.append(torch.cat([t, t[-1:].expand((length - n,) + tuple(t.shape[1:]))], 0))
    return torch.stack(rows, 0)


def concat_descriptors(descs: Sequence[Descriptor]) -> Descriptor:
    """Concatenate descriptor dicts along the grasp dim (keys all of them have); a differing dim 1 is edge-padded."""
    descs = [d for d in descs if d]
    if not descs:
        return {}
    out = {}
    for k in [k for k in descs[0] if all(k in d for d in descs)]:  # keys every part has
        parts = [d[k] for d in descs]
        if parts[0].dim() >= 2 and len({int(p.shape[1]) for p in parts}) > 1:
            length = max(int(p.shape[1]) for p in parts)
            parts = [pad_stack(list(p), length) if p.shape[1] != length else p for p in parts]
        out[k] = torch.cat(parts, 0)
    return out
