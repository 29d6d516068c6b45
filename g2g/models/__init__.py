"""The method's networks (registry kind ``backbone``), in plain torch.

- hand point-cloud encoders ``forward(points (B, N, 3)) -> (B, out_dim)``:
  ``pvcnn`` (:mod:`g2g.models.pvcnn`) and ``pointnet`` (:mod:`g2g.models.pointnet`);
- the per-hand VAE :class:`g2g.models.vae.HandVAE` (not registered: it is configured by ``[vae]``);
- the object encoder :mod:`g2g.models.object_encoder` (global + local tokens; LION stand-in);
- bridge backbones ``forward(t (B,), z (B, Z), cond: BridgeCondition) -> (B, num_outputs, Z)``:
  ``uvit`` (:mod:`g2g.models.uvit`) and ``mlp`` (:mod:`g2g.models.mlp_bridge`).

Importing any module here is cheap (torch and g2g.config only): the registry imports all of them
to list the ``backbone`` kind. Sizes at paper and tiny scale: docs/METHOD.md.
"""
