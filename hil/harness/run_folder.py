"""The layout of a HIL run folder (``fourwics hil --out DIR``) and its re-use.

    DIR/run.mcap       every frame of the run (the logger)
    DIR/report.json    the report (``run.status``, targets, timing, ride)
    DIR/report.md      the same for people
    DIR/plots/*.png    the plots
    DIR/secoc/         keys.json, the run's own random SecOC key set (mode 0600; not with
                       --keys FILE or --development-keys), state/NODE.json, the ECUs'
                       non-volatile freshness state (trip counters, highest accepted)
    DIR/nodes/         node internals: run_config.json, processes.json, NAME.log
                       (stdout and stderr of each node), NAME.stats.json, NAME.ready,
                       plant.progress, plant_result.json; with faults NAME.faults.json
                       (a fault plan), NAME.run_config.json (that node's bus),
                       faults_NAME.PID.json (injector counts), faults_run.json

Re-use: a run into a folder that holds an earlier run first removes that run's
artefacts (the files above, by name, nothing else), so no file of the earlier run is
left next to the new one; files the user put there are kept. A non-empty folder that
holds no run is refused (exit code 2): we never delete files that are not ours.
"""

from __future__ import annotations

import contextlib
from pathlib import Path

from hil.harness.outputs import OutputPathError, probe_folder

MCAP_NAME = "run.mcap"
REPORT_JSON = "report.json"
REPORT_MD = "report.md"
PLOTS_DIR = "plots"
NODE_DIR = "nodes"
RUN_CONFIG_NAME = "run_config.json"
PROCESSES_NAME = "processes.json"
TRANSPORT_FLOOR_NAME = "transport_floor.json"  # hil.harness.transport_floor, before the run
TIMER_FLOOR_NAME = "timer_floor.json"  # hil.harness.timer_floor, before the run
# top-level files of a run, and the markers that say a folder holds one
TOP_FILES = (MCAP_NAME, REPORT_JSON, REPORT_MD)
# node internals by pattern (in nodes/, and at the top level in the old flat layout)
NODE_PATTERNS = ("*.ready", "*.stats.json", "*.stats.json.tmp", "*.log", "plant.progress",
                 "plant_result.json", "plant_result.json.tmp", RUN_CONFIG_NAME,
                 PROCESSES_NAME, TRANSPORT_FLOOR_NAME, TIMER_FLOOR_NAME, ".write-probe-*",
                 f"*.{RUN_CONFIG_NAME}", "*.faults.json", "faults_*.json")
LEGACY_LOG_DIR = "logs"  # the old layout's stdout/stderr folder
SECOC_DIR = "secoc"
KEYS_NAME = "keys.json"  # DIR/secoc/keys.json: the run's key set
STATE_DIR = "state"  # DIR/secoc/state/NODE.json


def run_keys_path(out: Path) -> Path:
    """Where a run's own key set is kept."""
    return Path(out) / SECOC_DIR / KEYS_NAME


def run_state_dir(out: Path) -> Path:
    """Where a run's ECUs keep their SecOC state (with the run's own keys)."""
    return Path(out) / SECOC_DIR / STATE_DIR


def key_state_dir(keys: Path) -> Path:
    """Where the ECUs of a vehicle whose key file is ``keys`` keep their SecOC state:
    beside it (``KEYS.state/``), so every run with those keys shares it."""
    keys = Path(keys)
    return keys.with_name(keys.stem + ".state")


class RunFolderError(ValueError):
    """The folder cannot take a run (exit code 2, nothing touched)."""


def node_dir(out: Path) -> Path:
    """Where a run's node internals are (the old flat layout: the run folder itself)."""
    nodes = Path(out) / NODE_DIR
    return nodes if nodes.is_dir() or not (Path(out) / RUN_CONFIG_NAME).is_file() else Path(out)


def holds_run(out: Path) -> bool:
    """True if ``out`` holds (part of) an earlier fourwics run."""
    out = Path(out)
    return (any((out / n).is_file() for n in (*TOP_FILES, RUN_CONFIG_NAME))
            or (out / NODE_DIR / RUN_CONFIG_NAME).is_file())


def run_artefacts(out: Path) -> list[Path]:
    """The files of an earlier run in ``out`` that a new run removes."""
    out = Path(out)
    found = [out / n for n in TOP_FILES if (out / n).is_file()]
    plots = out / PLOTS_DIR
    if plots.is_dir():
        found += sorted(plots.glob("*.png"))
    for folder in (out / NODE_DIR, out):
        if folder.is_dir():
            for pattern in NODE_PATTERNS:
                found += sorted(p for p in folder.glob(pattern) if p.is_file())
    secoc = out / SECOC_DIR
    if secoc.is_dir():
        found += [p for p in (secoc / KEYS_NAME,) if p.is_file()]
        found += sorted(p for p in (secoc / STATE_DIR).glob("*.json*") if p.is_file())
    logs = out / LEGACY_LOG_DIR
    if logs.is_dir():
        found += sorted(p for p in logs.glob("*.log") if p.is_file())
    return list(dict.fromkeys(found))


def check_run_folder(out: Path) -> bool:
    """Refuse a folder that cannot take a run; True when it holds an earlier run.

    Touches nothing. Raises :class:`RunFolderError` for a file, or a non-empty folder
    without a run.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise RunFolderError(f"output {out} exists and is not a directory")
    if not out.is_dir():
        return False
    if holds_run(out):
        return True
    try:
        entries = sorted(p.name for p in out.iterdir())
    except OSError as exc:
        raise RunFolderError(f"output directory {out} is not readable: "
                             f"{exc.strerror or exc}") from exc
    if entries:
        shown = ", ".join(entries[:3]) + (", ..." if len(entries) > 3 else "")
        raise RunFolderError(f"output directory {out} is not empty and holds no fourwics run "
                             f"({shown}); give a new or empty folder")
    return False


def make_run_folder(out: Path) -> Path:
    """Create ``out`` (and parents) and prove it writable; undo what it created on failure."""
    try:
        return probe_folder(Path(out), keep=True)
    except OutputPathError as exc:
        raise RunFolderError(f"output directory {exc}") from exc


def clear_earlier_run(out: Path) -> list[Path]:
    """Remove an earlier run's artefacts (by name) and its then-empty sub-folders."""
    out = Path(out)
    removed = []
    for path in run_artefacts(out):
        with contextlib.suppress(FileNotFoundError):
            path.unlink()
            removed.append(path)
    for sub in (PLOTS_DIR, NODE_DIR, LEGACY_LOG_DIR):
        with contextlib.suppress(OSError):  # not empty: the user's files stay
            (out / sub).rmdir()
    return removed


def drop_empty_logs(folder: Path) -> None:
    """Remove zero-byte node logs (a node that printed nothing)."""
    for log in Path(folder).glob("*.log"):
        with contextlib.suppress(OSError):
            if log.stat().st_size == 0:
                log.unlink()
