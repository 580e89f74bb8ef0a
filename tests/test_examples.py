"""The examples that are data (issue 19 item 5): the sweep spec and the valve-command CSV run
through the command line as the README shows them, cut short."""

from pathlib import Path

import pyarrow.parquet as pq

from excavator_mj.cli import main

ROOT = Path(__file__).resolve().parents[1]


def test_the_sweep_example_runs_a_few_draws(tmp_path, capsys):
    out = tmp_path / "sweep"
    status = main(["sweep", str(ROOT / "examples" / "sweep_robustness.toml"), "--out", str(out),
                   "--set", "random.n=2", "--no-figures", "--worst", "0", "--threads", "1"])
    assert status == 0, capsys.readouterr().err
    table = pq.read_table(out / "runs.parquet")
    assert table.num_rows == 2 * 3  # draws x the spec's three controllers
    tip = table.column("tip_error_max_m").to_pylist()
    assert all(0.0 < v < 0.5 for v in tip), tip
    assert (out / "summary.md").is_file()


def test_the_valve_command_csv_drives_an_open_loop_run(tmp_path, capsys):
    rec = tmp_path / "valves.npz"
    status = main(["simulate", "--command", str(ROOT / "examples" / "valves.csv"), "--duration", "1.0",
                   "--record", str(rec)])
    assert status == 0, capsys.readouterr().err
    import numpy as np

    with np.load(rec) as z:
        assert np.any(np.abs(z["command"]) > 0.0) and np.all(np.isfinite(z["q"]))
