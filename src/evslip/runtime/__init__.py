"""The online system: the three-stage slip-control loop, its sources, gripper sinks and logs.

- :mod:`~evslip.runtime.stages`: ``Stage``, ``TaskScript`` (TOML task scripts), ``StageMachine``;
- :mod:`~evslip.runtime.pipeline`: ``Pipeline``, features -> windows -> detection -> control ->
  safety -> sink, with the fault policies;
- :mod:`~evslip.runtime.sources`: file replay (real time or as fast as possible), the simulator,
  push sources, ROS topics, live cameras (optional packages);
- :mod:`~evslip.runtime.sinks`: the ``GripperSink`` protocol and the simulated, Baxter, Float64
  topic and callback grippers;
- :mod:`~evslip.runtime.latency`, :mod:`~evslip.runtime.runlog`: real-time accounting and the
  HDF5 run log (``read_runlog``);
- :mod:`~evslip.runtime.runner`: ``run`` (the loop of ``evslip run``) and ``LiveSession`` (the
  transport-agnostic core of the ROS node).

Every public name is importable from the package (``from evslip.runtime import Pipeline,
TaskScript``), loaded on first use. See ``docs/runtime.md`` and ``docs/api.md``.
"""

from evslip.core.lazy import lazy_exports

#: The public names of the stage and the module each lives in.
_EXPORTS = {
    "evslip.runtime.stages": (
        "Stage", "StageChange", "StageMachine", "TaskScript", "load_task",
    ),
    "evslip.runtime.pipeline": (
        "Pipeline", "StepResult", "GripCommand", "Fault",
    ),
    "evslip.runtime.sources": (
        "Packet", "RealTimeClock", "ReplaySource", "SimulationSource", "QueueSource",
        "RosTopicSource", "NeuromorphicDriversSource", "DvCameraSource", "DvNetworkSource",
        "make_source",
    ),
    "evslip.runtime.sinks": (
        "GripperSink", "NullSink", "CallbackSink", "SimulatedGripperSink", "Float64TopicSink",
        "BaxterGripperSink", "make_sink",
    ),
    "evslip.runtime.runlog": (
        "RunLogWriter", "RunLog", "read_runlog",
    ),
    "evslip.runtime.latency": (
        "LatencyRecorder", "LatencySummary", "Percentiles",
    ),
    "evslip.runtime.runner": (
        "run", "RunReport", "LiveSession", "realtime_gc",
    ),
}
__all__, __getattr__, __dir__ = lazy_exports(globals(), _EXPORTS)
