"""The grasp simulator: MuJoCo physics, a marker seen through the finger, a DVS pixel model.

Every public name is importable from the package (``from evslip.sim import Simulation``),
loaded on first use: importing the package imports nothing heavy, and only the physics
modules need ``mujoco``, the ``[sim]`` extra. The modules:

- :mod:`evslip.sim.scene` (MJCF scene), :mod:`evslip.sim.gripper` (grip percent to force),
  :mod:`evslip.sim.ft` (ATI Nano17), :mod:`evslip.sim.scenarios` (the paper's protocols),
  :mod:`evslip.sim.truth` (ground truth), :mod:`evslip.sim.simulation` (closed loop),
  :mod:`evslip.sim.outputs` (files of ``evslip simulate``);
- :mod:`evslip.sim.camera`, :mod:`evslip.sim.marker`, :mod:`evslip.sim.illumination`,
  :mod:`evslip.sim.dvs` (what the DAVIS sees and how its pixels respond).

>>> from evslip.sim.simulation import Simulation        # doctest: +SKIP
>>> step = Simulation("load", seed=1).advance_to(500_000)  # doctest: +SKIP
"""

from evslip.core.lazy import lazy_exports

#: The public names of the stage and the module each lives in.
_EXPORTS = {
    "evslip.sim.simulation": (
        "Simulation", "SimStep", "SimResult",
    ),
    "evslip.sim.scenarios": (
        "Scenario", "Phase", "Move", "Vibration", "WeightDrop", "make_scenario",
    ),
    "evslip.sim.scene": (
        "Scene", "SceneParams",
    ),
    "evslip.sim.gripper": (
        "GripperParams", "GripperState",
    ),
    "evslip.sim.ft": (
        "FTParams", "FTSensor",
    ),
    "evslip.sim.truth": (
        "SlipThresholds", "SlipEpisode", "SlipTracker", "slip_episodes",
    ),
    "evslip.sim.outputs": (
        "write_outputs", "truth_document",
    ),
    "evslip.sim.camera": (
        "PinholeCamera",
    ),
    "evslip.sim.marker": (
        "MarkerRenderer", "SHAPES",
    ),
    "evslip.sim.illumination": (
        "Illumination", "IlluminationConfig", "LedConfig", "ILLUMINATION_PRESETS",
    ),
    "evslip.sim.dvs": (
        "DvsParams", "DvsPixelModel", "DVS_PRESETS", "get_dvs_params",
    ),
    "evslip.sim.vision": (
        "VisionPipeline",
    ),
}
__all__, __getattr__, __dir__ = lazy_exports(globals(), _EXPORTS)
