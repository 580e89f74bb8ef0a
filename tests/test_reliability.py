"""Nothing breaks, nothing is lost (issue 9, section 2): the real command line in a subprocess
with hostile input. Every user mistake is one stderr line and exit 2 with no traceback; a run
that diverges exits 3 and keeps its partial outputs beside the requested ones; a killed run
leaves no temporary files; old outputs survive every failure."""

from __future__ import annotations

import json
import os
import resource
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from excavator_mj.paths import control_dir

EXE = [sys.executable, "-m", "excavator_mj"]
ENV = {**os.environ, "MPLBACKEND": "Agg"}
BINARY = bytes(range(256)) * 4  # not UTF-8, not TOML
LATIN1 = "name = \"pelle m\u00e9canique\"\n".encode("latin-1")
HUGE = "9" * 400  # an integer no float can hold
DIVERGE = ["--controller", "p", "--set", "disturbance.amplitude=1e8"]  # the bucket runs past its stroke end


def cli(*args, cwd, timeout=240, **kw):
    return subprocess.run([*EXE, *map(str, args)], capture_output=True, text=True, cwd=cwd, env=ENV,
                          timeout=timeout, **kw)


def one_line(r, status=2, needle=None):
    """Exit ``status``, exactly one stderr line (containing ``needle``), no traceback."""
    assert r.returncode == status, (r.returncode, r.stdout[-2000:], r.stderr)
    assert "Traceback" not in r.stderr and "Traceback" not in r.stdout, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    if needle is not None:
        assert needle in lines[0], lines[0]
    return lines[0]


def leftovers(folder: Path) -> list[str]:
    """Temporary files, staging folders and MuJoCo logs anywhere under ``folder``."""
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*")
                  if p.name.startswith(".") or p.name == "MUJOCO_LOG.TXT" or ".partial" in p.name)


def test_a_design_on_the_identified_plants_reads_the_working_directorys_identification(tmp_path, monkeypatch):
    from excavator_mj.synthesis.design import load_design

    monkeypatch.chdir(tmp_path)
    shipped = load_design("identified_paper.toml")
    (tmp_path / "control").mkdir()
    text = (control_dir() / "identified.toml").read_text(encoding="utf-8")
    b0 = shipped["boom"].plant.num[0][0][-1]
    (tmp_path / "control" / "identified.toml").write_text(text.replace(repr(float(b0)), repr(float(b0) * 2), 1))
    here = load_design("identified_paper.toml")
    assert here["boom"].plant.num[0][0][-1] == pytest.approx(2 * b0)  # not the shipped file beside the design
    assert here["arm"].plant.num[0][0][-1] == pytest.approx(shipped["arm"].plant.num[0][0][-1])


@pytest.fixture
def files(tmp_path):
    """A working folder with hostile input files, a file where a folder belongs, and good
    earlier outputs that no failure may touch."""
    (tmp_path / "binary.toml").write_bytes(BINARY)
    (tmp_path / "latin1.toml").write_bytes(LATIN1)
    (tmp_path / "huge.toml").write_text(f"[plant]\npayload_kg = {HUGE}\n")
    (tmp_path / "huge_scn.toml").write_text(f"[disturbance]\nseed = {HUGE}\n")
    design = (control_dir() / "paper.toml").read_text(encoding="utf-8")
    (tmp_path / "huge_design.toml").write_text(design.replace("kp = 15.0", f"kp = {HUGE}", 1))
    (tmp_path / "names_binary.toml").write_text(
        design.replace('name = "paper"', 'name = "x"\nplants = "binary.toml"', 1), encoding="utf-8")
    rate = next(line for line in design.splitlines() if line.startswith("rate_hz"))
    (tmp_path / "fast_design.toml").write_text(design.replace(rate, "rate_hz = 1e9", 1), encoding="utf-8")
    (tmp_path / "rate9e4.toml").write_text(design.replace(rate, "rate_hz = 9e4", 1), encoding="utf-8")
    (tmp_path / "tiny_w2.toml").write_text(design.replace("W2 = { num = [0.1]", "W2 = { num = [1e-300]", 1), encoding="utf-8")
    (tmp_path / "afile").write_text("I am a file\n")
    (tmp_path / "long_ref.csv").write_text("t,boom,arm,bucket\n0,0.5,-1.5,-0.7\n1,0.5,-1.5,-0.7\n"
                                           "2,0.5,-1.5,-0.7\n1e9,0.5,-1.5,-0.7\n")
    os.mkfifo(tmp_path / "fifo")  # opening it would wait for a writer forever
    good = tmp_path / "good"
    good.mkdir()
    for name in ("r.npz", "m.json", "r.rrd"):
        (good / name).write_bytes(b"a good earlier output\n")
    return tmp_path


def good_outputs_intact(folder: Path) -> None:
    for name in ("r.npz", "m.json", "r.rrd"):
        p = folder / "good" / name
        assert p.read_bytes() == b"a good earlier output\n", p


LONG = "x" * 300
MISTAKES = [  # (arguments, what the one stderr line must name)
    # unreadable input files, anywhere a file is read
    (["simulate", "--params", "binary.toml"], "not UTF-8"),
    (["simulate", "--params", "latin1.toml"], "not UTF-8"),
    (["simulate", "--controller", "p", "--scenario", "binary.toml"], "not UTF-8"),
    (["design", "--plants", "{tmp}/binary.toml"], "not UTF-8"),
    (["design", "--plants", "{tmp}/names_binary.toml"], "binary.toml"),
    (["simulate", "--params", "/dev/zero"], "not a regular file"),
    (["simulate", "--command", "/dev/zero"], "not a regular file"),
    (["design", "--plants", "/dev/zero"], "not a regular file"),
    (["simulate", "--controller", "p", "--set", "trajectory.reference_csv=/dev/zero"], "not a regular file"),
    (["simulate", "--params", "afile/x.toml"], "x.toml"),
    # numbers that do not fit, seeds that are not seeds
    (["simulate", "--set", f"plant.payload_kg={HUGE}"], "too large"),
    (["simulate", "--params", "huge.toml"], "too large"),
    (["simulate", "--controller", "p", "--scenario", "huge_scn.toml"], "too large"),
    (["design", "--plants", "{tmp}/huge_design.toml"], "too large"),
    (["identify", "--seed", "-1"], "--seed"),
    (["identify", "--seed", "1.5"], "--seed"),
    (["simulate", "--controller", "p", "--set", "disturbance.seed=-3"], "disturbance.seed"),
    # one value per --set
    (["simulate", "--set", "plant.payload_kg=1\nplant.bulk_modulus = 2"], "more than one value"),
    # runs that cannot finish: refused before running, with the limit
    (["simulate", "--controller", "p", "--set", "trajectory.duration=1e9"], "at most"),
    (["simulate", "--controller", "p", "--set", "trajectory.reference_csv=long_ref.csv"], "at most"),
    (["simulate", "--controller", "p", "--set", "controller.design=fast_design.toml"], "rate_hz"),
    (["simulate", "--controller", "p", "--set", "controller.design=rate9e4.toml", "--set", "trajectory.duration=100"],
     "at most"),
    (["reproduce", "--set", "controller.design=rate9e4.toml", "--set", "trajectory.duration=100"], "at most"),
    # outputs: empty, too long, a file where a folder belongs; checked before the run, for every output
    (["simulate", "--record", ""], "empty"),
    (["simulate", "--controller", "p", "--json", ""], "empty"),
    (["reproduce", "--out", ""], "empty"),
    (["identify", "--json", ""], "empty"),
    (["simulate", "--record", LONG + ".npz"], "too long"),
    (["simulate", "--controller", "p", "--rrd", LONG + ".rrd"], "too long"),
    (["identify", "--out", LONG + ".toml"], "too long"),
    (["reproduce", "--out", LONG], "too long"),
    (["simulate", "--record", "afile/r.npz"], "is a file"),
    (["simulate", "--record", "/dev/null"], "not a regular file"),
    (["simulate", "--controller", "p", "--json", "fifo"], "not a regular file"),
    (["simulate", "--controller", "p", "--json", "m.json", "--out", "afile"], "afile"),
    (["identify", "--plots", "afile"], "afile"),
    (["identify", "--json", "ok.json", "--rrd", "afile/x.rrd"], "is a file"),
    (["design", "--json", "ok.json", "--plots", "afile"], "afile"),
    (["reproduce", "--out", "afile"], "afile"),
    (["simulate", "--controller", "p", "--json", "x.out", "--record", "./x.out"], "same file"),
    (["identify", "--json", "control/identified.toml"], "same file"),
    # reproduce checks everything before it identifies anything
    (["reproduce", "--identify", "--set", "plant.bulk_modulus=-1"], "plant.bulk_modulus"),
    (["reproduce", "--identify", "--set", "trajectory.start=[50,0]"], "out of reach"),
    (["reproduce", "--identify", "--set", "trajectory.reference_csv=nope.csv"], "nope.csv"),
    (["reproduce", "--identify", "--out", "afile/o"], "is a file"),
    (["simulate", "--params", "fifo"], "not a regular file"),
    # numerical trouble: scipy's BadCoefficients warnings must not add lines
    (["design", "--plants", "{tmp}/tiny_w2.toml"], "W2"),
    # designs that do not exist
    (["reproduce", "--set", "controller.design=nope.toml"], "nope.toml"),
    (["simulate", "--controller", "p", "--set", "controller.design=nope.toml"], "nope.toml"),
]


#: one of each kind, also through a real subprocess (the rest run in-process through the same main())
_SUBPROCESS_CASES = ("simulate --params binary.toml", "simulate --command /dev/zero",
                     f"simulate --set plant.payload_kg={HUGE}", "identify --seed -1",
                     "simulate --set plant.payload_kg=1\nplant.bulk_modulus = 2",
                     "simulate --controller p --set trajectory.duration=1e9", "simulate --record ",
                     f"simulate --record {LONG}.npz", "identify --plots afile",
                     "reproduce --identify --set trajectory.start=[50,0]", "reproduce --set controller.design=nope.toml",
                     "identify --json control/identified.toml", "design --plants {tmp}/tiny_w2.toml")
IN_SUBPROCESS = [k for k, (a, _) in enumerate(MISTAKES) if " ".join(a) in _SUBPROCESS_CASES]
assert len(IN_SUBPROCESS) == len(_SUBPROCESS_CASES)


def _check_refused(files, r, needle, t0):
    one_line(r, 2, needle)
    assert time.perf_counter() - t0 < 60  # refused before any long work
    assert "doublet" not in r.stdout and "[1/4]" not in r.stdout  # no experiment, no identification ran
    assert not (files / "ok.json").exists() and not (files / "m.json").exists()
    assert not (files / "control").exists() and not (files / "out").exists()
    assert leftovers(files) == []
    good_outputs_intact(files)


@pytest.mark.parametrize("k", IN_SUBPROCESS, ids=[" ".join(MISTAKES[k][0])[:60] for k in IN_SUBPROCESS])
def test_user_mistakes_in_a_subprocess_are_one_line_and_exit_2(files, k):
    args, needle = MISTAKES[k]
    t0 = time.perf_counter()
    _check_refused(files, cli(*[a.format(tmp=files) for a in args], cwd=files), needle, t0)


@pytest.mark.parametrize("args,needle", MISTAKES, ids=[" ".join(a)[:60] for a, _ in MISTAKES])
def test_every_user_mistake_is_one_line_and_exit_2(files, args, needle, monkeypatch, capsys):
    """The whole list through the command's main() (a traceback would fail the test)."""
    from excavator_mj.cli import main

    monkeypatch.chdir(files)
    monkeypatch.setenv("RUST_LOG", "off")
    t0 = time.perf_counter()
    try:
        status = main([a.format(tmp=files) for a in args])
    except SystemExit as exc:  # argparse's errors
        status = exc.code
    out, err = capsys.readouterr()
    _check_refused(files, subprocess.CompletedProcess(args, status, out, err), needle, t0)


_ROOT_WITHOUT_RO_MOUNT = os.geteuid() == 0 and not (os.path.isdir("/proc/sys") and not os.access("/proc/sys", os.W_OK))


@pytest.mark.skipif(_ROOT_WITHOUT_RO_MOUNT, reason="root writes anywhere except read-only mounts")
def test_read_only_output_folder_is_refused_before_the_run(tmp_path):
    if os.geteuid() == 0:
        ro = Path("/proc/sys")  # a read-only mount even for root
    else:
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o555)
    for args in (["simulate", "--record", ro / "r.npz"], ["identify", "--json", ro / "i.json"],
                 ["reproduce", "--out", ro / "out"], ["simulate", "--controller", "p", "--rrd", ro / "r.rrd"]):
        one_line(cli(*args, cwd=tmp_path), 2, "not writable")


def test_closed_stdout_pipe_is_one_line(tmp_path):
    p = subprocess.Popen([*EXE, "simulate", "--doublet", "arm", "--duration", "0.5"], cwd=tmp_path, env=ENV,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    p.stdout.close()  # the reader went away (like `| head -0`)
    with p.stderr:
        err = p.stderr.read()
    p.wait(timeout=120)
    assert p.returncode == 2 and "Traceback" not in err, err
    assert len(err.strip().splitlines()) == 1 and "broken pipe" in err, err


def _small_disk(limit_bytes):
    def limit():  # writes beyond the limit fail with EFBIG, as on a full disk
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit_bytes, limit_bytes))
    return limit


@pytest.mark.parametrize("args", [  # writes fail part-way (the JSON fits, the record or recording not): no old file replaced
    ["simulate", "--doublet", "boom", "--duration", "0.2", "--record", "good/r.npz", "--rrd", "good/r.rrd"],
    ["simulate", "--controller", "p", "--set", "trajectory.hold=0", "--json", "good/m.json", "--rrd", "good/r.rrd"],
])
def test_full_disk_is_one_line_and_keeps_the_old_output(files, args):
    r = cli(*args, cwd=files, preexec_fn=_small_disk(20_000))
    one_line(r, 2, "File too large")
    good_outputs_intact(files)
    assert leftovers(files) == []


def test_diverged_run_exits_3_and_keeps_partial_outputs_beside_the_good_ones(files):
    r = cli("simulate", *DIVERGE, "--record", "good/r.npz", "--json", "good/m.json", "--rrd", "good/r.rrd",
            "--out", "good/run", cwd=files)
    line = one_line(r, 3, "t = ")
    assert "stopped" in line and "stroke end" in line
    good_outputs_intact(files)
    for name in ("r.partial.npz", "m.partial.json", "r.partial.rrd", "run.partial/metrics.json",
                 "run.partial/record.npz", "run.partial/fig14_tip_error.png"):
        assert (files / "good" / name).is_file(), name
        assert name in line.replace("good/", "") or "/" in name
    assert not (files / "good" / "run").exists()  # nothing where a good output belongs
    m = json.loads((files / "good" / "m.partial.json").read_text())
    assert "stroke end" in m["error"] and m["warnings"]
    assert not (files / "MUJOCO_LOG.TXT").exists()
    assert [p for p in leftovers(files) if ".partial" not in p] == []


def test_sigterm_mid_write_removes_temp_files_and_keeps_the_old_output(files):
    """Wait until the recording's temporary file exists, then SIGTERM: exit 143, one line, the
    good output untouched, no temporary file."""
    p = subprocess.Popen([*EXE, "simulate", "--controller", "p", "--rrd", "good/r.rrd", "--json", "good/m.json"],
                         cwd=files, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and p.poll() is None:
        if any(n.startswith(".r.rrd.") for n in os.listdir(files / "good")):
            break
        time.sleep(0.002)
    assert p.poll() is None, "the run ended before its recording was written"
    p.send_signal(signal.SIGTERM)
    out, err = p.communicate(timeout=60)
    assert p.returncode == 128 + signal.SIGTERM, (p.returncode, err)
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1 and "SIGTERM" in err, err
    assert (files / "good" / "r.rrd").read_bytes() == b"a good earlier output\n"
    assert leftovers(files) == []


def test_stale_temp_files_of_a_killed_run_go_at_the_next_write(files):
    dead = subprocess.Popen(["true"])
    dead.wait()
    stale = [files / "good" / f".r.npz.{dead.pid}.abcd1234.npz", files / "good" / f".good.{dead.pid}.abcd1234.staging",
             files / "good" / f"..r.npz.{dead.pid}.abcd1234.npz.{dead.pid}.efgh5678.npz"]  # staged, then atomic
    stale[0].write_bytes(b"half a record")
    stale[2].write_bytes(b"half a record")
    stale[1].mkdir()
    (stale[1] / "metrics.json").write_text("{")
    mine = files / "good" / ".notes.txt"  # not a temporary name: never touched
    mine.write_text("user's own dot file")
    r = cli("simulate", "--doublet", "boom", "--duration", "0.2", "--record", "good/r.npz", cwd=files)
    assert r.returncode == 0, r.stderr
    assert not stale[0].exists() and not stale[2].exists() and stale[1].exists()  # only the output's own temp files ...
    r = cli("simulate", "--controller", "p", "--set", "trajectory.hold=0", "--out", "good", cwd=files)
    assert r.returncode == 0, r.stderr
    assert not stale[1].exists() and mine.exists()  # ... and a folder's stale staging at its next write


def test_reproduce_checks_the_reused_identification_first(tmp_path):
    (tmp_path / "control").mkdir()
    (tmp_path / "control" / "identified.toml").write_text("[boom]\nnum = [1.0]\nden = 'no'\n")
    t0 = time.perf_counter()
    one_line(cli("reproduce", "--out", "o", cwd=tmp_path), 2, "identified.toml")
    assert time.perf_counter() - t0 < 60 and not (tmp_path / "o").exists()
    (tmp_path / "control" / "identified.toml").write_bytes(BINARY)
    one_line(cli("reproduce", "--out", "o", cwd=tmp_path), 2, "not UTF-8")


def test_meaningless_identification_is_refused_with_its_fit(tmp_path):
    good = (control_dir() / "identified.toml").read_text(encoding="utf-8")
    (tmp_path / "id.toml").write_text(good, encoding="utf-8")
    r = cli("identify", "--joint", "bucket", "--no-reversed", "--noise", "10", "--out", "id.toml", "--json", "id.json",
            cwd=tmp_path)
    line = one_line(r, 2, "fit")
    assert "bucket" in line and "%" in line and "--force" in line
    assert "bucket max_inertia: ARX(" in r.stdout and "bucket min_inertia: ARX(" in r.stdout  # progress per experiment
    assert (tmp_path / "id.toml").read_text(encoding="utf-8") == good  # the earlier models survive
    assert not (tmp_path / "id.json").exists() and leftovers(tmp_path) == []


def test_warnings_are_errors_clean_and_hopeless_runs_say_so(tmp_path):
    r = subprocess.run([sys.executable, "-W", "error", "-m", "excavator_mj", "simulate", "--controller", "p+ff",
                        "--set", "plant.supply_pressure=3e6", "--json", "m.json"],
                       capture_output=True, text=True, cwd=tmp_path, env=ENV, timeout=240)
    assert r.returncode == 0 and r.stderr == "", r.stderr
    assert "WARNING: valves saturated" in r.stdout and "did not follow" in r.stdout
    m = json.loads((tmp_path / "m.json").read_text())
    assert any("saturated" in w for w in m["warnings"]) and any("tip error" in w for w in m["warnings"])
    assert m["scenario"]["controller"]["kind"] == "p+ff"  # the controller that ran
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()


def test_open_loop_summary_flags_relief_and_cavitation(tmp_path):
    r = cli("simulate", "--doublet", "boom", "--amplitude", "1", "--width", "0.5", "--duration", "2", cwd=tmp_path)
    assert r.returncode == 0 and r.stderr == "", r.stderr
    assert "warning: relief valve open" in r.stdout and "warning: cavitation" in r.stdout


def test_diverged_reproduce_writes_beside_a_good_output_folder(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "report.md").write_text("a good earlier report")
    r = cli("reproduce", "--no-rrd", "--no-breakdown", "--no-studies", "--no-machine", "--no-dig", "--set", "disturbance.amplitude=1e8",
            cwd=tmp_path)
    line = one_line(r, 3, "stopped")
    assert "t = " in line and "out.partial" in line
    assert (out / "report.md").read_text() == "a good earlier report" and [p.name for p in out.iterdir()] == ["report.md"]
    assert "stroke end" in (tmp_path / "out.partial" / "report.md").read_text()
    assert json.loads((tmp_path / "out.partial" / "metrics.json").read_text())["runs"][0]["warnings"]


def test_a_signal_during_the_renames_of_a_set_waits_until_the_set_is_complete(tmp_path, monkeypatch, ctrl_c):
    from excavator_mj.fileio import OutputFiles, write_text

    real_replace = os.replace

    def replace_then_interrupt(src, dst):  # Ctrl-C arrives right after the first rename
        real_replace(src, dst)
        os.kill(os.getpid(), signal.SIGINT)

    with pytest.raises(KeyboardInterrupt):
        with OutputFiles() as files:
            for name in ("a.json", "b.json", "c.json"):
                write_text(files.stage(tmp_path / name), name)
            monkeypatch.setattr(os, "replace", replace_then_interrupt)
            files.commit()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.json", "b.json", "c.json"]  # all, no temp left


def test_a_sigkilled_runs_temp_files_go_at_the_next_write(files):
    """SIGKILL cannot be handled: its temporary files stay, until the next write of that output."""
    p = subprocess.Popen([*EXE, "simulate", "--controller", "p", "--rrd", "good/r.rrd"], cwd=files, env=ENV,
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and p.poll() is None:
        if any(n.startswith(".r.rrd.") for n in os.listdir(files / "good")):
            break
        time.sleep(0.002)
    p.kill()
    p.wait(timeout=60)
    assert p.returncode == -signal.SIGKILL, "the run ended before its recording was written"
    assert leftovers(files) != [] and (files / "good" / "r.rrd").read_bytes() == b"a good earlier output\n"
    r = cli("simulate", "--doublet", "boom", "--duration", "0.2", "--rrd", "good/r.rrd", cwd=files)
    assert r.returncode == 0, r.stderr
    assert leftovers(files) == [] and (files / "good" / "r.rrd").read_bytes()[:4] != b"a go"


def test_library_use_writes_no_mujoco_log_and_prints_no_mujoco_warning(tmp_path):
    """A MuJoCo warning (a NaN control) in plain library use: no MUJOCO_LOG.TXT in the working
    folder and nothing on stderr (the simulator reads MjData.warning itself)."""
    code = ("import mujoco\nfrom excavator_mj.plant.sim import Simulator\ns = Simulator()\n"
            "s.data.ctrl[0] = float('nan')\nmujoco.mj_step(s.model, s.data)\n"
            "assert s.data.warning[mujoco.mjtWarning.mjWARN_BADCTRL].number == 1\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path, env=ENV, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "WARNING" not in r.stderr and r.stderr.strip() == "", r.stderr
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()


def test_identify_refuses_to_write_models_over_a_design_file(tmp_path):
    design = tmp_path / "mine.toml"
    text = (control_dir() / "paper.toml").read_text(encoding="utf-8")
    design.write_text(text, encoding="utf-8")
    one_line(cli("identify", "--joint", "bucket", "--out", design, cwd=tmp_path), 2, "design file")
    assert design.read_text(encoding="utf-8") == text
