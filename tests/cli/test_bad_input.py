"""Bad input a user could give the CLI: one ``error:`` line, exit code 2, nothing overwritten."""

from __future__ import annotations

import os

import pytest

from evslip.cli.main import main

CASES = [
    # outputs that are inputs, or each other
    (["run", "{good}", "--quiet", "--sampling-s", "0.0025", "--log", "{good}"],
     "is the input file"),
    (["features", "{npy}", "--out", "{npy}"], "is the input file"),
    (["detect", "{good}", "--approach", "baseline", "--sampling-s", "0:0.001", "--out", "{good}"], "is the input file"),
    (["detect", "{good}", "--approach", "baseline", "--sampling-s", "0:0.001", "--out", "{out}/a.json", "--windows",
      "{out}/a.json"], "are the same file"),
    # figures only as PNG / PDF / SVG, refused before any work
    (["detect", "{good}", "--approach", "baseline", "--sampling-s", "0:0.001", "--plot", "{out}/p.xyz"], "write a figure"),
    (["control", "--surface", "{out}/s.raw"], "write a figure"),
    # numbers out of range
    (["info", "{good}", "--chunk-size", "100000000000"], "--chunk-size"),
    (["detect", "{good}", "--approach", "baseline", "--sampling-s", "0:0.001", "--window-us", "9223372036854775808"],
     "--window-us"),
    (["run", "{good}", "--quiet", "--sampling-s", "nan"], "finite number of seconds"),
    (["run", "{good}", "--quiet", "--grasp-s", "inf"], "finite number of seconds"),
    (["run", "{good}", "--quiet", "--speed", "0"], "--speed"),
    (["simulate", "noise", "--duration", "inf", "--out", "{out}/sim"], "finite number"),
    (["simulate", "noise", "--seed", "-1", "--out", "{out}/sim"], "--seed"),
    (["control", "--edge", "-5", "--corner", "10"], "a count of events"),
    # files that are not what they are named
    (["run", "{good}", "--quiet", "--task", "{png}"], "not UTF-8 text"),
    (["convert", "{good}", "{good}/x.npy"], "Not a directory"),
    (["convert", "{neg}", "{out}/n.bag"], "cannot hold negative times"),
    (["detect", "{good}", "--approach", "edge", "--detector", "fast", "--sampling-s", "0:0.001"],
     "labels no"),
]


@pytest.fixture()
def files(tmp_path):
    good = tmp_path / "good.txt"
    good.write_text("".join(f"{t} {t % 200} {t % 150} {t % 2}\n" for t in range(1, 4000, 3)))
    neg = tmp_path / "neg.txt"
    neg.write_text("-5 1 1 1\n3 2 2 0\n")
    png = tmp_path / "img.png"
    png.write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(range(256)))
    npy = tmp_path / "ev.npy"
    assert main(["convert", str(good), str(npy)]) == 0
    return {"good": good, "neg": neg, "png": png, "npy": npy, "out": tmp_path}


@pytest.mark.parametrize("argv_tail,match", CASES, ids=[" ".join(c[0][:2]) + f" #{i}"
                                                        for i, c in enumerate(CASES)])
def test_bad_input_is_one_error_line_and_nothing_is_overwritten(files, capsys, argv_tail,
                                                                 match):
    before = {k: v.read_bytes() for k, v in files.items() if k != "out"}
    capsys.readouterr()
    argv = [a.format(**files) for a in argv_tail]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert err.startswith("error: ") and len(err.strip().splitlines()) == 1, err
    assert match in err, err
    for key, content in before.items():
        assert files[key].read_bytes() == content, f"{key} was changed"


def test_a_device_or_a_symlink_target_is_refused(files, capsys, tmp_path):
    link = tmp_path / "link.npy"
    link.symlink_to(tmp_path / "elsewhere.npy")
    for target in (str(link), os.devnull):
        assert main(["convert", str(files["good"]), target, "--format", "npy"]) == 2
        assert "cannot write" in capsys.readouterr().err
    assert link.is_symlink() and not (tmp_path / "elsewhere.npy").exists()
    assert os.path.exists(os.devnull) and not os.path.isfile(os.devnull)
