"""An approach that counts edges is refused with a detector that labels none (issue 14 item 5).

Before, ``detect(..., approach="feature", detector="fast")`` ran and could never flag a slip
(e-FAST has no edge class): the "0 false slips" of e-FAST and ARC* came from that.
"""

import dataclasses

import numpy as np
import pytest

from evslip.core import DAVIS240C, EventArray, make_events
from evslip.detection import detect
from evslip.detection.detectors import check_labels_fit
from evslip.errors import ConfigError
from evslip.features import make_detector


def _events():
    rng = np.random.default_rng(0)
    n = 4000
    t = np.sort(rng.integers(0, 2_000_000, n))
    return EventArray(make_events(t, rng.integers(0, 240, n), rng.integers(0, 180, n),
                                  rng.integers(0, 2, n)), DAVIS240C)


@pytest.mark.parametrize("detector,preset", [("fast", None), ("arcstar", None),
                                             ("harris", "rpg")])
@pytest.mark.parametrize("approach", ["feature", "edge"])
def test_detect_refuses_edges_from_a_detector_without_them(approach, detector, preset):
    with pytest.raises(ConfigError, match="labels no edges"):
        detect(_events(), approach=approach, detector=detector, preset=preset,
               sampling=(0.0, 0.5))


@pytest.mark.parametrize("detector", ["fast", "arcstar"])
def test_corner_approach_with_corner_only_detectors_runs(detector):
    res = detect(_events(), approach="corner", detector=detector, preset=None,
                 sampling=(0.0, 0.5))
    assert res.detector == detector


def test_check_labels_fit_accepts_harris_paper_and_the_corner_approach():
    check_labels_fit("feature", make_detector("harris", preset="paper"))
    check_labels_fit("corner", make_detector("fast"))
    check_labels_fit("baseline", make_detector("arcstar"))


def test_runtime_pipeline_refuses_it_too():
    from evslip.runtime.pipeline import Pipeline
    from evslip.runtime.stages import TASK_PRESETS

    task = dataclasses.replace(TASK_PRESETS["paper"], detector="arcstar", preset=None)
    with pytest.raises(ConfigError, match="labels no edges"):
        Pipeline(task, geometry=DAVIS240C)
    ok = dataclasses.replace(task, approach="corner")
    Pipeline(ok, geometry=DAVIS240C).close()
