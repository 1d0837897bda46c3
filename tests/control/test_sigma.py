"""Issue 15 item 12: a Gaussian sigma whose square underflows (1e-300) is a clean ConfigError,
with no NumPy RuntimeWarning printed before the ``error:`` line."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from evslip.cli.main import main
from evslip.control import load_controller, paper_controller_path
from evslip.control.membership import MIN_SIGMA, Gaussian, make_membership
from evslip.errors import ConfigError

SIGMA = "10.616522503600239"


@pytest.mark.parametrize("sigma", [1e-300, 5e-324, 1e-160])
def test_tiny_sigma_is_a_config_error(sigma):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(ConfigError, match="sigma"):
            Gaussian(0.0, sigma)
        with pytest.raises(ConfigError, match="sigma"):
            make_membership("gaussian", [0.0, sigma])


def test_smallest_sigma_samples_without_warnings():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        g = Gaussian(0.0, MIN_SIGMA)
        y = g.sample(np.array([-1e300, -1.0, 0.0, 1e-151, 1.0, 1e300]))
    assert y[2] == 1.0 and y[0] == y[1] == y[4] == y[5] == 0.0


@pytest.mark.parametrize("sigma", ["1e-300", "1e-200"])
def test_cli_prints_only_the_error(tmp_path, capsys, sigma):
    text = paper_controller_path().read_text(encoding="utf-8")
    assert f"params = [100.0, {SIGMA}]" in text
    cfg = tmp_path / "c.toml"
    cfg.write_text(text.replace(f"params = [100.0, {SIGMA}]", f"params = [100.0, {sigma}]", 1),
                   encoding="utf-8")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(ConfigError, match="sigma >= "):
            load_controller(cfg)
    capsys.readouterr()
    assert main(["control", "--config", str(cfg), "--edge", "10", "--corner", "5"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "sigma" in err, err
    assert "Warning" not in err and err.count("\n") == 1, err
