"""Contacts of grasps on their object, shared by the contact and gwh costs (via g2g.grasp.contacts).

* Contact *maps* (contact cost): object surface samples within ``threshold`` of the hand surface points
  (:func:`g2g.grasp.contacts.contact_map`); kept as indices into the object's samples.
* Hand-side contacts (gwh cost): hand surface points within ``threshold`` of the object, with the object's
  outward normals (:func:`g2g.grasp.contacts.compute_contacts`, as the authors' wrench hulls).
"""

from __future__ import annotations

import hashlib

import numpy as np
import torch

from g2g.costs.batch import GraspBatch
from g2g.grasp.contacts import ContactConfig, compute_contacts, contact_map

ContactList = list[tuple[torch.Tensor, torch.Tensor | None]]


def samples_key(points: torch.Tensor) -> int:
    """A 63-bit fingerprint of an object's sample points (descriptors built on the same samples share it)."""
    data = np.ascontiguousarray(points.detach().cpu().to(torch.float32).numpy()).tobytes()
    return int.from_bytes(hashlib.sha1(data).digest()[:8], "little") >> 1


def contact_map_sets(batch: GraspBatch, threshold: float, num_object_points: int,
                     seed: int = 0) -> tuple[torch.Tensor, torch.Tensor] | None:
    """(object samples (P, 3), contact map (B, P) bool), or None when the batch gives explicit contact points."""
    if batch.contacts is not None:
        return batch.contacts.object_points, batch.contacts.contact_map.bool()
    if batch.contact_points is not None:
        return None
    if batch.hand is None or batch.obj is None or batch.g is None:
        raise ValueError("need GraspBatch.contacts, contact_points, or hand + obj + g to find contacts")

    with torch.no_grad():
        hp = batch.hand.surface_points(batch.g)
        p, _ = batch.obj.surface_samples(num_object_points, seed=seed)
        op = torch.as_tensor(p, dtype=hp.dtype, device=hp.device)
        return op, contact_map(op, hp, threshold=threshold).bool()


def hand_contacts(batch: GraspBatch, threshold: float, max_contacts: int, num_object_points: int,
                  seed: int = 0) -> ContactList:
    """Per-grasp (points (k, 3), outward object normals (k, 3)): given, or g2g.grasp.contacts.compute_contacts."""
    c = batch.contacts
    if c is None:
        given = batch.contact_list()
        if given is not None:
            return given
        if batch.hand is None or batch.obj is None or batch.g is None:
            raise ValueError("need GraspBatch.contacts, contact_points + contact_normals, or hand + obj + g")

        cfg = ContactConfig(threshold=threshold, num_object_points=num_object_points, max_contacts=max_contacts,
                            seed=seed)
        c = compute_contacts(batch.hand, batch.obj, batch.g, cfg)
    return [c.contacts(i) for i in range(int(c.mask.shape[0]))]


def _set_generator(seed: int, p: torch.Tensor) -> torch.Generator:
    """A generator seeded by ``seed`` and the set's own content: a grasp's resampling never depends on its batch."""
    data = np.ascontiguousarray(p.detach().cpu().to(torch.float32).numpy()).tobytes()
    h = int.from_bytes(hashlib.sha1(data + int(seed).to_bytes(8, "little", signed=True)).digest()[:8], "little")
    return torch.Generator().manual_seed(h >> 1)


def resample_indices(counts: list[int], k: int, method: str = "random", points: list[torch.Tensor] | None = None,
                     seed: int = 0) -> list[torch.Tensor | None]:
    """For each set of n_i items, k indices into it (None where n_i = 0).

    n_i >= k: k distinct items (uniformly at random, or farthest-point sampling of ``points`` for 'fps').
    0 < n_i < k: every item once, then k - n_i more drawn uniformly with replacement.
    The random draws of a set are seeded by ``seed`` and the set's points (given ``points``), so a grasp
    gets the same K points whichever batch or chunk it is described in.
    """
    out: list[torch.Tensor | None] = []
    for b, n in enumerate(counts):
        generator = _set_generator(seed, points[b]) if points is not None and n > 0 else None
        if n == 0:
            out.append(None)
        elif n >= k:
            if method == "fps":
                if points is None:
                    raise ValueError("fps resampling needs the points")
                out.append(_fps(points[b], k, generator))
            else:
                out.append(torch.randperm(n, generator=generator)[:k])
        else:
            out.append(torch.cat([torch.arange(n), torch.randint(0, n, (k - n,), generator=generator)]))
    return out


def resample(points: list[torch.Tensor], k: int, method: str = "random",
             seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    """Each (n_i, D) set -> exactly k rows (see :func:`resample_indices`): (B, k, D), valid (B,) (False: n_i = 0)."""
    if not points:
        raise ValueError("resample needs at least one set")
    D, dev = points[0].shape[-1], points[0].device
    dtype = points[0].dtype if points[0].is_floating_point() else torch.float32
    idx = resample_indices([int(p.shape[0]) for p in points], k, method, points, seed)
    out = torch.zeros(len(points), k, D, dtype=dtype, device=dev)
    valid = torch.zeros(len(points), dtype=torch.bool, device=dev)
    for b, (p, i) in enumerate(zip(points, idx)):
        if i is not None:
            out[b] = p[i.to(p.device)]
            valid[b] = True
    return out, valid


def _fps(p: torch.Tensor, k: int, generator: torch.Generator | None) -> torch.Tensor:
    n = p.shape[0]
    idx = torch.empty(k, dtype=torch.long)
    idx[0] = int(torch.randint(0, n, (1,), generator=generator))
    d = (p - p[idx[0]]).square().sum(-1)
    for s in range(1, k):
        idx[s] = int(d.argmax())
        d = torch.minimum(d, (p - p[idx[s]]).square().sum(-1))
    return idx
