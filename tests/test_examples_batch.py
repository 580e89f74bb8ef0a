"""The vectorised-controller example on the batch engine (issue 19 item 5): it runs and it
tracks the path about as well as our P + FF (a PD + FF from the same design). That a vectorised
controller's ``step`` is called once per control period per shard is checked in
tests/test_batch_session.py (test_a_vectorised_controller_equals_n_single_calls), not here."""

import runpy
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_the_vectorised_controller_example_runs(capsys):
    mine, ours = runpy.run_path(str(ROOT / "examples" / "vectorized_controller.py"), run_name="example")["main"](
        ["--quick", "--loads", "0,6000"])
    assert len(mine) == 2 and all(r.error is None and r.kind == "user" for r in mine)
    for m, o in zip(mine, ours):
        assert m.metrics["tip_error_max_m"] < 2.0 * o.metrics["tip_error_max_m"] + 0.01
    assert "vectorised PD + FF" in capsys.readouterr().out


def test_the_machine_example_prints_its_spec_and_its_design_tracks_the_path(capsys):
    """examples/machine_task.py --quick: the 20 t machine's spec sheet (inside the class's published
    ranges, docs/machine.md) and its own design on a 2 s piece of the paper path."""
    out = runpy.run_path(str(ROOT / "examples" / "machine_task.py"), run_name="example")["main"](["--quick"])
    text = capsys.readouterr().out
    reach = float(text.split("reach at ground ")[1].split(" m")[0])
    assert 9.5 <= reach <= 10.5, text
    pff, _, err0 = out["p+ff (machine.toml)"]
    dob, margin, err1 = out["p+ff+hinf-dob (machine.toml)"]
    assert err0 is None and err1 is None and 0.0 < margin < 1.0
    assert dob < 0.03 and dob < pff + 0.005  # the DOB at least as good as P + FF on this short piece
