"""Post-processing of detector grasps: a list of small stages, named in a policy's TOML.

Every detector returns its raw grasps; its policy's :class:`~hggd_sim.postprocess.pipeline.Pipeline`
(by default :data:`~hggd_sim.postprocess.pipeline.DEFAULT_PIPELINE`) turns them into the
ranked batch the robot executes. See ``docs/pipeline.md``.
"""
