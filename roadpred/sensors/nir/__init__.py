"""The NIR night camera's renderer: its own room inside the simulator (issue 23).

:mod:`~roadpred.sensors.nir.renderer` (``NirRenderer``: three GL passes in one OpenGL context) on the
headless GL :mod:`~roadpred.sensors.nir.backend`; the scene :mod:`~roadpred.sensors.nir.meshes` and
:mod:`~roadpred.sensors.nir.agent_meshes`, the :mod:`~roadpred.sensors.nir.materials` at ~850 nm and a
sequence's :mod:`~roadpred.sensors.nir.look`; the GL :mod:`~roadpred.sensors.nir.passes`, their
:mod:`~roadpred.sensors.nir.uniforms` and :mod:`~roadpred.sensors.nir.glsl` source; the models the passes
compute -- :mod:`~roadpred.sensors.nir.photometry`, :mod:`~roadpred.sensors.nir.weather`, other road users'
:mod:`~roadpred.sensors.nir.lights` -- and after them the camera's :mod:`~roadpred.sensors.nir.exposure`
(auto-exposure, motion blur, rolling shutter) and :mod:`~roadpred.sensors.nir.optics`;
:mod:`~roadpred.sensors.nir.numpy_path` is the old numpy shading, kept as a reference.
"""
