"""The Grasp2Grasp method glued together: what each training stage learns from, and the translators.

Stages (each a :class:`g2g.train.module.TrainModule` run by :class:`g2g.train.trainer.Trainer`):

* ``vae``       one per hand: observation points -> latent -> grasp (:mod:`g2g.method.vae_stage`);
* ``objects``   the object encoder, pretrained by autoencoding the object set (:mod:`g2g.method.objects_stage`);
* ``bridge``    [SF]²M between frozen source and target latents, coupled per object by minibatch OT
                under the configured ground cost (:mod:`g2g.method.bridge_stage`);
* ``diffusion`` the paper's generative baseline over target latents (:mod:`g2g.method.diffusion_stage`).

:mod:`g2g.method.runs` owns the run-folder layout and builds trained models back from a run;
:mod:`g2g.method.translators` turns them into :class:`g2g.translator.Translator` s.
"""
