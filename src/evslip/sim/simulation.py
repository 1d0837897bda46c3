"""The closed-loop grasp simulator: physics, marker, lights and DVS pixels, stepped together.

>>> sim = Simulation("load", seed=1)                                  # doctest: +SKIP
>>> step = sim.advance_to(1_000_000)   # everything produced in (0, 1 s]  # doctest: +SKIP
>>> sim.command_grip(40.0)             # the controller's answer           # doctest: +SKIP
>>> result = Simulation("load", seed=1).run_open_loop()                    # doctest: +SKIP

Each physics step (0.5 ms) the simulator

1. moves the gripper base's set point along the scenario's script (plus vibration), applies
   the gripper's actual force (:mod:`evslip.sim.gripper`, lag and rate limit) and steps MuJoCo;
2. records a ground-truth row (:mod:`evslip.sim.truth`) and, at the sensor's rate, an F/T
   reading (:mod:`evslip.sim.ft`);
3. looks at the marker's pose relative to the camera finger. If it changed at all, the
   marker is rendered at sub-step times (poses interpolated linearly between the physics
   steps; schedule: :mod:`evslip.sim.vision`) and each frame, times the illumination, goes
   to the DVS pixel model. If it is exactly unchanged the last reflectance image is
   reused: it is re-lit only if the illumination changes, and the pixel model still sees one
   frame per physics step so that its noise keeps running. A moving LED's field is computed
   at key frames (every ``light_period_us`` and at the corners of its path) and interpolated
   linearly for the frames in between.

Only what changes is rendered; with a static marker and steady light a step costs one call
of the pixel model. Determinism: the same scenario, seed and settings give byte-identical
events (MuJoCo is deterministic; every random source is seeded from ``seed``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

import numpy as np

from evslip.core.dtype import EVENT_DTYPE
from evslip.core.geometry import SensorGeometry
from evslip.errors import ConfigError, SimulationError
from evslip.sim.ft import WRENCH_DTYPE, FTParams, FTSensor
from evslip.sim.gripper import GripperState, check_percent
from evslip.sim.scenarios import Scenario, make_scenario, vibration_offsets
from evslip.sim.scene import Scene
from evslip.sim.truth import TRUTH_DTYPE, SlipThresholds, SlipTracker
from evslip.sim.vision import VisionPipeline

#: Settling time before t = 0: the grasp and the contacts come to rest unrecorded.
PREROLL_S = 0.3
#: Where the weight waits when the scenario drops nothing (out of reach of the gripper).
WEIGHT_PARK_M = (-0.3, 0.4, 0.3)
#: Force opening the fingers on release (N per finger).
OPEN_FORCE_N = 3.0


@dataclass(frozen=True)
class SimStep:
    """What one :meth:`Simulation.advance_to` produced: events, F/T samples and truth rows
    with ``t`` in ``(previous t_us, t_us]``."""

    t_us: int
    events: np.ndarray
    wrench: np.ndarray
    truth_rows: np.ndarray


@dataclass
class SimResult:
    """A whole open-loop run."""

    scenario: Scenario
    geometry: SensorGeometry
    events: np.ndarray
    wrench: np.ndarray
    truth_rows: np.ndarray
    truth: dict
    preview: dict = field(default_factory=dict)


class Simulation:
    """A grasp trial that advances on request and takes grip commands (closed loop).

    Parameters
    ----------
    scenario:
        A :class:`~evslip.sim.scenarios.Scenario`, or a scenario name (built with ``seed``).
    seed:
        Seeds the DVS noise, the F/T noise and the vibration (and the scenario, when given by
        name).
    noise:
        DVS preset name (``evslip.sim.dvs.DVS_PRESETS``: ``clean``, ``davis240c``, ``noisy``) or a
        ``DvsParams``.
    scripted_grip:
        Apply the scenario's scripted grip commands (open-loop recordings). A closed-loop
        caller passes False and commands the grip itself.
    vision:
        Render and run the DVS (False: physics, F/T and truth only, much faster).
    camera:
        ``evslip.sim.camera.PinholeCamera`` (default: its defaults).
    render_period_us, max_px_per_frame:
        Render scheduling (see :mod:`evslip.sim.vision`).
    render_eps_px:
        Deprecated and ignored (a ``DeprecationWarning`` if given): every pose change is
        rendered, so no accumulated motion can be released as a burst of events.
    thresholds:
        Slip ground-truth thresholds (default :class:`~evslip.sim.truth.SlipThresholds()`).
    ft:
        F/T sensor model (default: the scenario's).
    light_period_us:
        Key-frame period of the moving LED's field (its path corners are key frames too);
        frames in between interpolate it linearly. 0: evaluate it at every frame.
    """

    def __init__(self, scenario: Scenario | str, *, seed: int = 0, noise="davis240c",
                 scripted_grip: bool = True, vision: bool = True, camera=None,
                 render_period_us: int = 100, max_px_per_frame: float = 0.25,
                 render_eps_px: float | None = None, thresholds: SlipThresholds | None = None,
                 ft: FTParams | None = None, light_period_us: int = 2000) -> None:
        if isinstance(scenario, str):
            scenario = make_scenario(scenario, seed=seed)
        if not isinstance(scenario, Scenario):
            raise ConfigError(f"scenario must be a Scenario or a name, got {type(scenario).__name__}")
        if int(light_period_us) < 0:
            raise ConfigError("light_period_us must be >= 0")
        if int(render_period_us) < 1 or not (max_px_per_frame > 0):
            raise ConfigError("render_period_us >= 1 and max_px_per_frame > 0 are required")
        if render_eps_px is not None:
            import warnings

            warnings.warn("Simulation(render_eps_px=...) is deprecated and ignored: every "
                          "pose change is rendered (docs/sim.md, Rendering schedule)",
                          DeprecationWarning, stacklevel=2)
        self.scenario = scenario
        self.seed = int(seed)
        seeds = np.random.SeedSequence([self.seed, scenario.seed]).generate_state(4)
        self.scene = Scene(scenario.scene)
        self.step_us = round(self.scene.timestep_s * 1e6)
        if abs(self.step_us * 1e-6 - self.scene.timestep_s) > 1e-12:
            raise ConfigError("the physics timestep must be a whole number of microseconds")
        self.gripper = GripperState(scenario.gripper, scenario.grip_percent)
        if scripted_grip:
            for t_s, pct in scenario.grip_schedule:
                self.gripper.command(pct, t_s)
        self.ft_params = ft if ft is not None else scenario.ft
        self.ft_sensor = FTSensor(self.ft_params, seed=int(seeds[0]))
        self._ft_period_us = self.ft_params.period_us
        self._next_ft_us = 0
        self._vibration = vibration_offsets(scenario.vibration, int(seeds[1]))
        thresholds = SlipThresholds() if thresholds is None else thresholds
        self.tracker = SlipTracker(thresholds)
        self.thresholds = thresholds
        self._released = False
        self._release_cancelled = False
        self._box_half_mm = scenario.scene.box_size_m / 2 * 1e3
        self._t_us = 0            # physics time (recording clock)
        self._returned_us = 0     # everything with t <= this has been handed out
        self._pending_events: list[np.ndarray] = []
        self._pending_wrench: list[tuple] = []
        self._pending_truth: list[tuple] = []
        self._setup_initial_state()
        self.vision = None
        if vision:
            self.vision = VisionPipeline(scenario, camera=camera, noise=noise,
                                         seed=int(seeds[2]), render_period_us=render_period_us,
                                         max_px_per_frame=max_px_per_frame,
                                         light_period_us=light_period_us)
        self._pose = self._marker_pose()
        self._record(0)
        if self.vision is not None:
            self.vision.start(self._pose, 0)

    # -- set-up ---------------------------------------------------------------------------
    def _base_position(self) -> np.ndarray:
        sc = self.scenario
        return np.array([0.0, 0.0, sc.start_height_m + sc.grasp_offset_mm[1] * 1e-3])

    def _hand_target(self) -> np.ndarray:
        sc = self.scenario
        if sc.drop is None:
            return np.asarray(WEIGHT_PARK_M, dtype=float)
        box = self.scene.data.xpos[self.scene.body_box]
        p = sc.scene
        lift = p.box_size_m / 2 + p.weight_size_m / 2 + sc.drop.height_m
        return box + np.array([0.0, 0.0, lift])

    def _setup_initial_state(self) -> None:
        sc, scene = self.scenario, self.scene
        d = scene.data
        base = self._base_position()
        d.qpos[scene.qadr_arm] = base
        d.qpos[scene.qadr_box + 0] = sc.grasp_offset_mm[0] * 1e-3
        d.qpos[scene.qadr_box + 2] += sc.start_height_m
        scene.mujoco.mj_forward(scene.model, d)
        hand = self._hand_target()
        d.qpos[scene.qadr_weight:scene.qadr_weight + 3] = hand
        scene.hold_weight_at(hand)
        scene.mujoco.mj_forward(scene.model, d)
        n = round(PREROLL_S / scene.timestep_s)
        for _ in range(n):
            scene.set_grip_force(self.gripper.actual_n)
            scene.set_arm_target(base, np.zeros(3))
            scene.hold_weight_at(self._hand_target())
            scene.step()
        scene.begin()
        self._time_offset_s = scene.time_s

    # -- public API -----------------------------------------------------------------------
    @property
    def t_us(self) -> int:
        """Everything up to this time has been handed out."""
        return self._returned_us

    @property
    def geometry(self) -> SensorGeometry:
        if self.vision is None:
            from evslip.core.geometry import DAVIS240C

            return DAVIS240C
        return self.vision.geometry

    @property
    def camera(self):
        return None if self.vision is None else self.vision.camera

    def command_grip(self, percent: float, t_us: int | None = None) -> None:
        """Command the grip (0-100 %) at ``t_us`` (default: now). It reaches the fingers after
        the gripper's latency and lag. A command after the release closes the gripper again."""
        value = check_percent(percent)
        t = self._returned_us if t_us is None else int(t_us)
        if t < self._t_us:
            t = self._t_us  # the past cannot be changed: apply at the earliest possible time
        self.gripper.command(value, t * 1e-6)
        release_s = self.scenario.release_s
        if release_s is not None and t >= round(release_s * 1e6):
            self._release_cancelled = True
            self._released = False

    def advance_to(self, t_us: int) -> SimStep:
        """Simulate up to ``t_us`` and return what was produced in ``(previous, t_us]``."""
        t_us = int(t_us)
        if t_us < self._returned_us:
            raise SimulationError(f"cannot go back in time: at {self._returned_us} us, asked "
                                  f"for {t_us} us")
        while self._t_us < t_us:
            self._physics_step()
        return self._hand_out(t_us)

    def iter_steps(self, duration_s: float | None = None, chunk_us: int = 50_000,
                   progress: Callable[[int, int], None] | None = None) -> Iterator[SimStep]:
        """Advance in chunks of ``chunk_us`` up to ``duration_s`` (default: the scenario's)."""
        end_us = round((self.scenario.duration_s if duration_s is None else duration_s) * 1e6)
        if end_us <= 0 or chunk_us <= 0:
            raise ConfigError("duration and chunk must be positive")
        while self._returned_us < end_us:
            step = self.advance_to(min(end_us, self._returned_us + chunk_us))
            if progress is not None:
                progress(step.t_us, end_us)
            yield step

    def run_open_loop(self, duration_s: float | None = None, *, chunk_us: int = 50_000,
                      progress: Callable[[int, int], None] | None = None) -> SimResult:
        """Run the scenario's script to the end and collect everything."""
        events, wrench, truth = [], [], []
        for step in self.iter_steps(duration_s, chunk_us, progress):
            events.append(step.events)
            wrench.append(step.wrench)
            truth.append(step.truth_rows)
        preview = {} if self.vision is None else self.vision.preview()
        return SimResult(self.scenario, self.geometry,
                         np.concatenate(events) if events else np.zeros(0, EVENT_DTYPE),
                         np.concatenate(wrench) if wrench else np.zeros(0, WRENCH_DTYPE),
                         np.concatenate(truth) if truth else np.zeros(0, TRUTH_DTYPE),
                         self.truth_dict(), preview)

    @property
    def truth(self) -> dict:
        """The ground truth so far (same as :meth:`truth_dict`)."""
        return self.truth_dict()

    def truth_dict(self) -> dict:
        """The ground truth so far as JSON-friendly data (``truth.json``)."""
        sc = self.scenario
        episodes = [ep.to_dict() for ep in self.tracker.episodes]
        cam = self.camera
        return {
            "scenario": sc.name,
            "seed": self.seed,
            "scenario_seed": sc.seed,
            "duration_us": self._returned_us,
            "slip_onsets_us": [ep["onset_us"] for ep in episodes],
            "slip_episodes": episodes,
            "slip_threshold": {"onset_mm_s": self.thresholds.onset_mm_s,
                               "onset_hold_us": self.thresholds.onset_hold_us,
                               "end_mm_s": self.thresholds.end_mm_s,
                               "end_hold_us": self.thresholds.end_hold_us,
                               "onset_disp_mm": self.thresholds.onset_disp_mm,
                               "contact_gap_mm": self.thresholds.contact_gap_mm,
                               "speed": "marker-centre speed relative to the finger pads in "
                                        "the plate plane + |omega| * half box edge, while "
                                        "the fingers are driven closed and the marker face "
                                        "is within contact_gap_mm of the camera plate; a "
                                        "slip needs onset_disp_mm of displacement relative "
                                        "to the pads"},
            "sampling_us": [0, round(sc.sampling_s * 1e6)],
            "phases": [{"name": ph.name, "start_us": round(ph.start_s * 1e6),
                        "end_us": round(ph.end_s * 1e6)} for ph in sc.phases],
            "drop_us": None if sc.drop is None else round(sc.drop.time_s * 1e6),
            "drop_height_m": None if sc.drop is None else sc.drop.height_m,
            "weight_kg": sc.scene.weight_mass_kg if sc.drop is not None else None,
            "grip_schedule": [{"t_us": round(t * 1e6), "percent": p} for t, p in sc.grip_schedule],
            "release_us": None if sc.release_s is None else round(sc.release_s * 1e6),
            "camera": None if cam is None else {
                "width": cam.geometry.width, "height": cam.geometry.height,
                "focal_length_mm": cam.focal_length_mm, "distance_mm": cam.distance_mm,
                "mm_per_pixel": cam.mm_per_pixel},
            "marker": {"shape": sc.marker_shape, "size_mm": sc.marker_size_mm},
            "physics": {"timestep_us": self.step_us, "friction_mu": sc.scene.friction_mu,
                        "box_mass_kg": sc.scene.box_mass_kg},
        }

    # -- internals ------------------------------------------------------------------------
    def _marker_pose(self) -> tuple[float, float, float]:
        offset, bx = self.scene.marker_pose()
        # Camera: looks along world +y; image u = world x, image v (down) = world -z.
        return (float(offset[0] * 1e3), float(-offset[2] * 1e3),
                float(math.atan2(-bx[2], bx[0])))

    def _physics_step(self) -> None:
        scene, sc = self.scene, self.scenario
        dt = scene.timestep_s
        t_s = self._t_us * 1e-6
        force = self.gripper.step(t_s, dt)
        # whole microseconds: in floating point t_s >= release_s could hold a step late
        if (sc.release_s is not None and self._t_us >= round(sc.release_s * 1e6)
                and not self._release_cancelled):
            self._released = True
        scene.set_grip_force(-OPEN_FORCE_N if self._released else force)
        pos, vel = sc.arm_offset(t_s + dt)
        vpos, vvel = self._vibration(t_s + dt)
        scene.set_arm_target(self._base_position() + pos + vpos, vel + vvel)
        if sc.drop is not None and not scene.weight_released:
            if self._t_us >= round(sc.drop.time_s * 1e6):
                scene.release_weight()
            else:
                scene.hold_weight_at(self._hand_target())
        scene.observe_step()
        prev_t, prev_pose = self._t_us, self._pose
        self._t_us += self.step_us
        self._pose = self._marker_pose()
        self._record(self._t_us)
        if self.vision is not None:
            ev = self.vision.step(prev_t, prev_pose, self._t_us, self._pose)
            if ev.size:
                self._pending_events.append(ev)

    def _record(self, t_us: int) -> None:
        scene = self.scene
        x_mm, y_mm, theta = self._pose
        vx, vz, wy = scene.slip_velocity()
        vx_mm, vy_mm = vx * 1e3, -vz * 1e3
        normal_cam = scene.normal_force("cam")
        offset, _ = scene.marker_pose()
        gap_mm = offset[1] * 1e3
        g = self.gripper
        actual = -OPEN_FORCE_N if self._released else g.actual_n
        # Grasped: the fingers are driven closed and the face is at the plate, whatever the
        # momentary normal force (see evslip.sim.truth).
        grasped = actual > 0 and abs(gap_mm) <= self.thresholds.contact_gap_mm
        speed = math.hypot(vx_mm, vy_mm) + abs(wy) * self._box_half_mm if grasped else 0.0
        slipping = self.tracker.update(t_us, speed, (x_mm, y_mm, theta * self._box_half_mm))
        box_z = float(scene.data.xpos[scene.body_box, 2])
        cmd_pct = 0.0 if self._released else g.percent
        cmd_n = 0.0 if self._released else g.commanded_n
        self._pending_truth.append((
            t_us, self.scenario.phase_at(t_us * 1e-6), x_mm, y_mm, theta, gap_mm,
            vx_mm, vy_mm, wy, speed, slipping, cmd_pct, cmd_n, actual,
            normal_cam, scene.normal_force("ft"), box_z, grasped))
        while self._next_ft_us <= t_us:
            f, tq = scene.plate_wrench("ft")
            reading = self.ft_sensor.measure(f, tq)
            self._pending_wrench.append((self._next_ft_us, *reading.tolist()))
            self._next_ft_us += self._ft_period_us

    def _hand_out(self, t_us: int) -> SimStep:
        if self._pending_events:
            events = (np.concatenate(self._pending_events) if len(self._pending_events) > 1
                      else self._pending_events[0])
            cut = int(np.searchsorted(events["t"], t_us, side="right"))
            out_events, rest = events[:cut], events[cut:]
            self._pending_events = [rest] if rest.size else []
        else:
            out_events = np.zeros(0, EVENT_DTYPE)
        wrench = [w for w in self._pending_wrench if w[0] <= t_us]
        self._pending_wrench = [w for w in self._pending_wrench if w[0] > t_us]
        truth = [r for r in self._pending_truth if r[0] <= t_us]
        self._pending_truth = [r for r in self._pending_truth if r[0] > t_us]
        self._returned_us = t_us
        return SimStep(t_us, out_events, np.array(wrench, dtype=WRENCH_DTYPE),
                       np.array(truth, dtype=TRUTH_DTYPE))
