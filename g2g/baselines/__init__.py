"""Baselines the paper compares against, each a :class:`g2g.translator.Translator` registered under kind ``baseline``.

* ``naive``: palm pose copied, joints copied finger by finger where the hands' fingers match;
* ``dex_retargeting``: the dex-retargeting package (position retargeting, free base, warm start);
* ``rfp``: RobotFingerPrint's unified gripper coordinate space (UGCS) transfer, our own code;
* ``crossdex``: a small MLP from source keypoints to the target grasp, trained on a teacher baseline.

They all read the query's ``source_g`` (the retargeting baselines retarget the source hand itself, not
an observation of it); :func:`g2g.baselines.common.require_source_g` says so when it is missing.
"""
