"""Where the shipped data lives: ``models/``, ``control/``, ``scenarios/`` and ``suite/``.

In a source checkout (or an editable install) they sit at the repository root; in a wheel
they are packaged under ``excavator_mj/_data/``.
"""

from pathlib import Path

_PKG = Path(__file__).resolve().parent


def _data_dir(name: str) -> Path:
    # an installed wheel carries its data; a source checkout (or editable install) has it at
    # the repository root. Never look in site-packages itself: site-packages/control is
    # python-control.
    packaged = _PKG / "_data" / name
    if packaged.is_dir():
        return packaged
    source = _PKG.parent / name
    if (_PKG.parent / "pyproject.toml").is_file() and source.is_dir():
        return source
    raise FileNotFoundError(f"cannot find the shipped '{name}/' directory near {_PKG}")


def models_dir() -> Path:
    return _data_dir("models")


def control_dir() -> Path:
    return _data_dir("control")


def scenarios_dir() -> Path:
    return _data_dir("scenarios")


def suite_dir() -> Path:
    """The benchmark suite's task files (``suite/*.toml``, docs/benchmark.md)."""
    return _data_dir("suite")


def resolve_control_file(name: str | Path) -> Path:
    """A design file: as given, else in ``./control/`` (where ``identify`` writes), else shipped.

    ``"paper.toml"``, ``"control/paper.toml"`` and an absolute path all work. A name that
    matches nothing is returned as given so the caller can report it.
    """
    p = Path(name)
    if _is_file(p) or _exists(p):
        return p
    rel = Path(*p.parts[1:]) if p.parts and p.parts[0] == "control" else p
    for base in (Path.cwd() / "control", control_dir()):
        if _is_file(base / rel):
            return base / rel
    return p


def _is_file(p: Path) -> bool:
    try:
        return p.is_file()
    except OSError:  # e.g. a name too long for the file system
        return False


def _exists(p: Path) -> bool:
    """Something is there (a device such as /dev/zero: the reader then says it is not a file)."""
    try:
        return p.exists() and not p.is_dir() and p.is_absolute()
    except OSError:
        return False
