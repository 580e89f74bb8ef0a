"""Keep numba's on-disk cache of the hydraulics kernels honest.

numba keys a cached function by its own file's time stamp and size only. The batch loop
(``batch_loop.run_steps``) inlines kernels of ``kernel.py``, which inline ``circuit.py``: a change
there leaves the cached loop running the old code (measured: a new column in the kernel's constant
table made every batch member's spool run away, 3.3 m of tip error, while the single run was
right); likewise the terrain's kernels inline ``soil.py``'s. :func:`drop_stale` hashes these sources and, when the hash differs from the one the
cache was built with, removes those modules' cache files before numba reads them; numba then
compiles afresh (about a minute of one core, once: 53.7 s on a clean export, 2026-12-21) and the stamp is rewritten. It runs when ``excavator_mj.plant``
is imported, before any kernel is called. A cache numba keeps elsewhere (an unwritable package
folder: ``NUMBA_CACHE_DIR`` or numba's user cache) is not reached; there a stale loop still needs
that folder cleared.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

#: the modules whose compiled code inlines each other (their caches go together): the batch loop
#: inlines the kernels, the circuit, the terrain's and soil's kernels; the tipping margins
#: (``stability``) inline the linkage's compiled closure
CHAINED = ("circuit", "kernel", "batch_loop", "soil", "terrain", "linkage", "stability")
#: their sources, and ``mjc``'s (MuJoCo's C functions and the address intrinsic they inline; no cache of its own)
SOURCES = CHAINED + ("mjc",)
STAMP = "jit_sources.sha256"


def sources_digest(folder: Path) -> str:
    h = hashlib.sha256()
    for name in SOURCES:
        h.update((folder / f"{name}.py").read_bytes())
    return h.hexdigest()


def cold_start(folder: Path | None = None) -> bool:
    """Whether the kernels will be compiled in this process (no numba cache of them yet, or it
    was just dropped as stale): about a minute before the first run, once per install or update."""
    folder = Path(folder) if folder is not None else Path(__file__).resolve().parent
    cache = folder / "__pycache__"
    return not any(cache.glob("kernel.*.nbi"))  # the single run's kernels (the batch loop adds a few s)


_ANNOUNCER: list = []


def announce_at_first_run(say) -> None:
    """Have ``say()`` called once, when the first plant run of this process starts, if the kernels
    are to be compiled then (the command line's note; input errors found before it stay one line)."""
    _ANNOUNCER[:] = [say] if cold_start() else []


def first_run() -> None:
    """Called as a plant run starts (Simulator.run, BatchSimulator.run): the pending note, once."""
    if _ANNOUNCER:
        _ANNOUNCER.pop()()


def drop_stale(folder: Path | None = None) -> bool:
    """Remove the chained modules' numba cache files if their sources changed since the cache
    was stamped; returns whether it removed any. Never raises (a read-only install keeps its cache)."""
    folder = Path(folder) if folder is not None else Path(__file__).resolve().parent
    cache = folder / "__pycache__"
    try:
        digest = sources_digest(folder)
        stamp = cache / STAMP
        if stamp.is_file() and stamp.read_text(encoding="ascii").strip() == digest:
            return False
        removed = False
        if cache.is_dir():
            for name in CHAINED:
                for f in list(cache.glob(f"{name}.*.nbi")) + list(cache.glob(f"{name}.*.nbc")):
                    f.unlink(missing_ok=True)
                    removed = True
        cache.mkdir(exist_ok=True)
        tmp = cache / f"{STAMP}.{os.getpid()}.tmp"
        tmp.write_text(digest + "\n", encoding="ascii")
        os.replace(tmp, stamp)
        return removed
    except OSError:
        return False
