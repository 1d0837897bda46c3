"""Ground truth the real rig cannot give: the object's motion relative to the finger.

One :data:`TRUTH_DTYPE` row per physics step. Marker coordinates are in the camera finger's
plate plane, as the camera sees them: ``x_mm`` along the finger's width (world x, image right),
``y_mm`` downwards (world -z, image down), ``theta_rad`` the box's rotation about the camera
axis; ``(0, 0)`` is the camera axis.

Slip is the box's motion relative to the finger pads while it is grasped:

- *Relative motion*: the marker centre relative to the camera finger in the plate plane, and
  the box's rotation about the camera axis counted at its rim (``|omega| * r``, ``r`` half the
  box edge). The two fingers move together in the plate plane, so this is the box's motion
  relative to both pads. The *slip speed* is its speed, the *slip displacement* its net change
  of position (``hypot(dx, dy) + r |dtheta|``).
- *Grasped*: the fingers are driven closed (the gripper's actual force is positive, not the
  release's opening force) and the marker face lies within ``contact_gap_mm`` (0.5 mm) of the
  camera plate. The normal force does not decide: during a fast slip MuJoCo's contact pushes
  the sliding plates apart for a step or two at a time (docs/sim.md, "plate chatter"), so the
  force drops to zero for a millisecond while the box keeps sliding between the closing pads
  (the gap stays below 0.26 mm, measured; 0.5 mm leaves twice that). A release reverses the
  finger drive at once; fingers that slid off the box's edge close far past its face. Not
  grasped: speed 0.
- A slip **starts** at the first sample of a run of slip speed above ``onset_mm_s`` (1 mm/s)
  during which the box moves more than ``onset_disp_mm`` (10 um) relative to the pads (and
  that lasts at least ``onset_hold_us``, 0 by default). 10 um is beyond the elastic micro-slip
  of a real sticking flat contact (a few um, reversible; the simulated one keeps < 0.01 um, see
  docs/sim.md) and 1/12 of a camera pixel (0.117 mm/px): the truth onset comes before any
  motion the camera can resolve. 1 mm/s lies far above the simulator's static creep (1e-4 um/s
  at a 3x friction margin, measured) and moves the marker only 0.5 um per 500 us window.
- A slip **ends** at the first sample of a run of at least ``end_hold_us`` (5 ms) below
  ``end_mm_s`` (0.5 mm/s, 2.5 um in 5 ms: stuck again).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from evslip.errors import ConfigError

TRUTH_DTYPE = np.dtype([
    ("t", "<i8"),                 # us since the start of the recording
    ("phase", "i1"),              # index into the scenario's phases
    ("x_mm", "<f4"), ("y_mm", "<f4"), ("theta_rad", "<f4"),  # marker pose on the plate
    ("gap_mm", "<f4"),            # marker face to camera plate distance (contact ~ 0)
    ("vx_mm_s", "<f4"), ("vy_mm_s", "<f4"), ("omega_rad_s", "<f4"),  # relative velocity
    ("slip_speed_mm_s", "<f4"),
    ("slipping", "?"),
    ("grip_cmd_pct", "<f4"), ("grip_cmd_n", "<f4"), ("grip_actual_n", "<f4"),
    ("normal_cam_n", "<f4"), ("normal_ft_n", "<f4"),  # true contact normal forces
    ("box_z_m", "<f4"),           # height of the box centre above the table
    ("grasped", "?"),             # fingers driven closed, face within contact_gap_mm
])


@dataclass(frozen=True)
class SlipThresholds:
    """Thresholds of the slip ground truth (see the module docstring for their reasons).

    ``onset_mm_s`` and ``onset_disp_mm``: a run of relative speed above ``onset_mm_s`` is a slip
    once the box has moved ``onset_disp_mm`` relative to the pads since the run started (and the
    run has lasted ``onset_hold_us``); its onset is the run's first sample. ``end_mm_s`` and
    ``end_hold_us``: the slip ends at the first sample of ``end_hold_us`` below ``end_mm_s``.
    ``contact_gap_mm``: the box counts as grasped while the fingers are driven closed and the
    marker face is this close to the camera plate.
    """

    onset_mm_s: float = 1.0
    onset_hold_us: int = 0
    end_mm_s: float = 0.5
    end_hold_us: int = 5000
    onset_disp_mm: float = 0.01
    contact_gap_mm: float = 0.5

    def __post_init__(self) -> None:
        if not (0 < self.end_mm_s <= self.onset_mm_s):
            raise ConfigError("SlipThresholds needs 0 < end_mm_s <= onset_mm_s")
        if self.onset_hold_us < 0 or self.end_hold_us < 0:
            raise ConfigError("SlipThresholds hold times must be >= 0")
        if not (self.onset_disp_mm >= 0 and self.contact_gap_mm > 0):
            raise ConfigError("SlipThresholds needs onset_disp_mm >= 0 and contact_gap_mm > 0")


@dataclass
class SlipEpisode:
    """One slip: ``onset_us``, ``end_us`` (None while ongoing), peak speed, marker travel."""

    onset_us: int
    end_us: int | None = None
    peak_mm_s: float = 0.0
    travel_mm: float = 0.0

    def to_dict(self) -> dict:
        return {"onset_us": self.onset_us, "end_us": self.end_us,
                "peak_mm_s": round(self.peak_mm_s, 4), "travel_mm": round(self.travel_mm, 5)}


@dataclass
class SlipTracker:
    """Streaming slip onset/end detector on the true relative motion (state survives any
    chunking)."""

    thresholds: SlipThresholds = field(default_factory=SlipThresholds)
    episodes: list[SlipEpisode] = field(default_factory=list)
    slipping: bool = False
    _run_start_us: int | None = None
    _run_peak: float = 0.0
    _run_travel: float = 0.0
    _run_origin: tuple[float, float, float] | None = None
    _last_t: int | None = None

    def update(self, t_us: int, speed_mm_s: float,
               pose_mm: tuple[float, float, float] | None = None) -> bool:
        """Feed one sample; returns whether the object is slipping (as of this sample).

        ``pose_mm`` is the box's position relative to the pads, ``(x_mm, y_mm, rim_mm)`` with
        ``rim_mm`` its rotation times the rim radius; the displacement of a run is measured
        from the pose at its first sample. Without it, the distance travelled in the run
        (speed integrated over time) stands in.
        """
        th = self.thresholds
        dt_s = 0.0 if self._last_t is None else (t_us - self._last_t) * 1e-6
        self._last_t = t_us
        if not self.slipping:
            if speed_mm_s > th.onset_mm_s:
                if self._run_start_us is None:
                    self._run_start_us = t_us
                    self._run_peak = 0.0
                    self._run_travel = 0.0
                    self._run_origin = pose_mm
                self._run_peak = max(self._run_peak, speed_mm_s)
                self._run_travel += speed_mm_s * dt_s
                if pose_mm is None or self._run_origin is None:
                    disp = self._run_travel
                else:
                    o = self._run_origin
                    disp = math.hypot(pose_mm[0] - o[0], pose_mm[1] - o[1]) + abs(pose_mm[2] - o[2])
                if disp > th.onset_disp_mm and t_us - self._run_start_us >= th.onset_hold_us:
                    self.slipping = True
                    self.episodes.append(SlipEpisode(self._run_start_us, None, self._run_peak,
                                                     self._run_travel))
                    self._run_start_us = None
            else:
                self._run_start_us = None
        else:
            ep = self.episodes[-1]
            ep.peak_mm_s = max(ep.peak_mm_s, speed_mm_s)
            ep.travel_mm += speed_mm_s * dt_s
            if speed_mm_s < th.end_mm_s:
                if self._run_start_us is None:
                    self._run_start_us = t_us
                if t_us - self._run_start_us >= th.end_hold_us:
                    self.slipping = False
                    ep.end_us = self._run_start_us
                    self._run_start_us = None
            else:
                self._run_start_us = None
        return self.slipping

    @property
    def onsets_us(self) -> list[int]:
        return [ep.onset_us for ep in self.episodes]


def slip_episodes(t_us: np.ndarray, speed_mm_s: np.ndarray,
                  thresholds: SlipThresholds = SlipThresholds(),
                  pose_mm: np.ndarray | None = None) -> list[SlipEpisode]:
    """Slip episodes of a whole series (the batch form of :class:`SlipTracker`); ``pose_mm``
    (optional, shape ``(n, 3)``) as in :meth:`SlipTracker.update`."""
    tracker = SlipTracker(thresholds)
    t_list = np.asarray(t_us).tolist()
    v_list = np.asarray(speed_mm_s).tolist()
    if pose_mm is None:
        for t, v in zip(t_list, v_list, strict=True):
            tracker.update(int(t), float(v))
    else:
        for t, v, p in zip(t_list, v_list, np.asarray(pose_mm, dtype=float).tolist(), strict=True):
            tracker.update(int(t), float(v), (p[0], p[1], p[2]))
    return tracker.episodes
