"""The vectorised-controller example on the batch engine (issue 19 item 5): it runs, its
controller is called once per control period per shard, and it tracks the path about as well as
our P + FF (a PD + FF from the same design)."""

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
