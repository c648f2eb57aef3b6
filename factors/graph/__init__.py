"""The hybrid estimator's keyframe loop, one unit per job (``fusion`` drives them):

- ``propagation``: the IMU across a keyframe interval, bridging short gaps and cutting the chain at long ones;
- ``step``: one keyframe step and the :class:`~hybrid_tio.factors.graph.step.FactorSource` interface
  every measurement type implements;
- ``sources``: the factor sources (relative poses, standstill);
- ``gate``: the chi-square gate on relative poses;
- ``recovery``: re-initialising the window after a cut or a smoother failure.
"""
