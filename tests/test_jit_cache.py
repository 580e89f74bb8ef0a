"""The numba cache of the chained kernels is dropped when any of their sources changes
(plant/jit_cache.py), so the batch loop never runs kernels older than the single run's."""

import shutil

from excavator_mj.plant import jit_cache


def _copy(tmp_path):
    from pathlib import Path

    src = Path(jit_cache.__file__).parent
    for name in jit_cache.SOURCES:
        shutil.copy(src / f"{name}.py", tmp_path / f"{name}.py")
    cache = tmp_path / "__pycache__"
    cache.mkdir()
    for name in jit_cache.CHAINED + ("hydraulics",):
        (cache / f"{name}.f-1.py311.nbi").write_bytes(b"x")
        (cache / f"{name}.f-1.py311.1.nbc").write_bytes(b"x")
    return cache


def test_a_changed_source_drops_the_chained_caches_only(tmp_path):
    cache = _copy(tmp_path)
    assert jit_cache.drop_stale(tmp_path)  # no stamp yet: dropped and stamped
    assert sorted(p.name for p in cache.glob("*.nb*")) == ["hydraulics.f-1.py311.1.nbc", "hydraulics.f-1.py311.nbi"]
    (cache / "kernel.f-1.py311.nbi").write_bytes(b"x")  # numba rebuilt it
    assert not jit_cache.drop_stale(tmp_path)  # same sources: kept
    assert (cache / "kernel.f-1.py311.nbi").exists()
    with open(tmp_path / "circuit.py", "a") as f:
        f.write("\n# changed\n")
    assert jit_cache.drop_stale(tmp_path)  # circuit.py changed: the kernel's and the loop's caches go too
    assert not (cache / "kernel.f-1.py311.nbi").exists()
    (cache / "terrain.f-1.py311.nbi").write_bytes(b"x")
    assert not jit_cache.drop_stale(tmp_path)
    with open(tmp_path / "soil.py", "a") as f:
        f.write("\n# changed\n")
    assert jit_cache.drop_stale(tmp_path)  # soil.py changed: the terrain's kernels (which inline it) go
    assert not (cache / "terrain.f-1.py311.nbi").exists()
    (cache / "stability.f-1.py311.nbi").write_bytes(b"x")
    assert not jit_cache.drop_stale(tmp_path)
    with open(tmp_path / "linkage.py", "a") as f:
        f.write("\n# changed\n")
    assert jit_cache.drop_stale(tmp_path)  # the closure changed: the tipping margins (which inline it) go
    assert not (cache / "stability.f-1.py311.nbi").exists()
    (cache / "batch_loop.f-1.py311.nbi").write_bytes(b"x")
    with open(tmp_path / "mjc.py", "a") as f:
        f.write("\n# changed\n")
    assert jit_cache.drop_stale(tmp_path)  # MuJoCo's externals / the intrinsic changed: the loop goes
    assert not (cache / "batch_loop.f-1.py311.nbi").exists()


def test_a_missing_or_readonly_folder_is_harmless(tmp_path):
    assert jit_cache.drop_stale(tmp_path / "nowhere") is False


def test_the_compile_note_comes_once_at_the_first_run_and_only_when_cold(tmp_path, monkeypatch):
    said = []
    monkeypatch.setattr(jit_cache, "cold_start", lambda folder=None: True)
    jit_cache.announce_at_first_run(lambda: said.append("compiling"))
    assert said == []  # nothing before a run (input errors stay one line)
    jit_cache.first_run()
    jit_cache.first_run()
    assert said == ["compiling"]
    monkeypatch.setattr(jit_cache, "cold_start", lambda folder=None: False)
    jit_cache.announce_at_first_run(lambda: said.append("again"))
    jit_cache.first_run()
    assert said == ["compiling"]  # a warm cache: no note


def test_cold_start_reads_the_cache_folder(tmp_path):
    assert jit_cache.cold_start(tmp_path)
    cache = tmp_path / "__pycache__"
    cache.mkdir()
    (cache / "kernel.hydraulics_step-1.py311.nbi").write_bytes(b"x")
    assert not jit_cache.cold_start(tmp_path)
