"""Issue 15 item 13: every command that reads a recording takes the same reader flags
(``--topic`` for a bag, ``--columns`` for text, ``--width/--height``, ``--on-unsorted``),
and a flag that does not apply to the input is one ``error:`` line."""

from __future__ import annotations

import json

import pytest

from evslip.cli.main import main

BAG = "ros/test_events_1.bag"
TOPIC = "/event_camera/events"


@pytest.mark.parametrize("command", [["info"], ["features"],
                                     ["detect", "--approach", "baseline", "--sampling-s",
                                      "0:0.5"]])
def test_every_reading_command_takes_the_bag_topic(shared_data, command, capsys):
    bag = str(shared_data / BAG)
    assert main([command[0], bag, *command[1:], "--topic", TOPIC, "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc  # the command read the bag through the named topic
    code = main([command[0], bag, *command[1:], "--topic", "/no/such/topic"])
    assert code == 2
    err = capsys.readouterr().err
    assert "\nerror:" in "\n" + err and "/no/such/topic" in err and "Traceback" not in err


@pytest.mark.parametrize("command", [["info"], ["features"],
                                     ["detect", "--approach", "baseline", "--sampling-s",
                                      "0:0.004"]])
def test_every_reading_command_takes_the_text_columns(shared_data, tmp_path, command, capsys):
    from evslip.io import open_events

    with open_events(shared_data / "davis240c/shapes_translation/events.txt",
                     chunk_size=20_000) as stream:
        ref = next(iter(stream))  # the first 20,000 events
    # the same events in another column order, under a header evslip cannot read
    text = tmp_path / "xytp.csv"
    e = ref
    with open(text, "w") as fh:
        fh.write("col_a,col_b,col_c,col_d\n")
        for row in zip(e["x"], e["y"], e["t"], e["p"], strict=True):
            fh.write(",".join(str(int(v)) for v in row) + "\n")
    assert main([command[0], str(text), *command[1:], "--columns", "xytp", "--json",
                 "--width", "240", "--height", "180"]) == 0
    doc = json.loads(capsys.readouterr().out)
    if command[0] == "info":
        assert doc["events"] == len(ref), doc
    code = main([command[0], str(shared_data / BAG), *command[1:], "--columns", "txyp"])
    assert code == 2
    err = capsys.readouterr().err
    assert err.startswith("error: --columns applies to text/CSV files")
