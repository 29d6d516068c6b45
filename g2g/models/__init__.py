"""The method's networks (registry kinds ``point_encoder`` and ``bridge_net``), in plain torch.

- hand point-cloud encoders (kind ``point_encoder``) ``forward(points (B, N, 3)) -> (B, out_dim)``:
  ``pvcnn`` (:mod:`g2g.models.pvcnn`) and ``pointnet`` (:mod:`g2g.models.pointnet`);
- the per-hand VAE :class:`g2g.models.vae.HandVAE` (not registered: it is configured by ``[vae]``);
- the object encoder :mod:`g2g.models.object_encoder` (global + local tokens; LION stand-in);
- bridge networks (kind ``bridge_net``) ``forward(t (B,), z (B, Z), cond: BridgeCondition) -> (B, num_outputs, Z)``:
  ``uvit``, ``uvit_cached``, ``uvit_shared`` (:mod:`g2g.models.uvit` ...) and ``mlp`` (:mod:`g2g.models.mlp_bridge`).

The two contracts are Protocols in :mod:`g2g.models.contracts`; docs/add_a_backbone.md adds one.

Importing any module here is cheap (torch and g2g.config only); the registry imports one only when
its name is used (``registry.BUILTINS``). Sizes at paper and tiny scale: docs/METHOD.md.
"""
