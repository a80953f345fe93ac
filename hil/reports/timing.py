"""Text, Markdown and PNG forms of a timing report (:mod:`hil.analysis.timing`).

Used by ``fourwics analyze`` and the HIL report (:mod:`hil.reports.hil_run`); library code
below the CLI.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np

from hil.analysis.faults import fault_text
from hil.analysis.timing import TimingResult

# -- text ----------------------------------------------------------------------------


def _fmt(value: Any, digits: int = 2) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.{digits}f}"
    return str(value)


def _problem_messages(report: dict[str, Any]) -> list[tuple[str, dict[str, Any]]]:
    keys = ("deadline_misses", "lost_frames", "crc_errors", "dlc_errors")
    return [(name, m) for name, m in sorted(report["messages"].items())
            if any(m.get(k) for k in keys)]


def source_line(report: dict[str, Any]) -> str | None:
    """Which reader read the log and whose clock its timestamps are (None: not known)."""
    src = report.get("source")
    if not src:
        return None
    res = src["timestamp_resolution_ns"]
    shown = f"{res // 1000} us" if res >= 1000 else f"{res} ns"
    return (f"{src['format']} read by {src['reader']}; timestamps: "
            f"{src['timestamp_source']} (resolution {shown})")


def summary_text(report: dict[str, Any], path: Path) -> str:
    """The short console summary."""
    lines = [
        f"{path}: {report['frames_total']} frames over {report['duration_s']:.1f} s, "
        f"{len(report['messages'])} messages, {report['unknown_frames']} unknown frames"
        f" ({100 * report.get('unknown_share', 0.0):.1f} %)"
    ]
    src = source_line(report)
    if src:
        lines.append(f"  {src}")
    log = report["log"]
    if not log["closed_cleanly"] and not report.get("source"):
        lines.append(f"  log was not closed cleanly: read {log['chunks']} complete chunks")
    for w in report.get("warnings", []):
        lines.append(f"  warning: {w}")
    problems = _problem_messages(report)
    if problems:
        lines.append("  messages with deadline misses / lost frames / CRC errors:")
        for name, m in problems:
            lines.append(
                f"    {name:<18} misses {_fmt(m['deadline_misses']):>5}  "
                f"lost {_fmt(m['lost_frames']):>5}  gaps {_fmt(m.get('gaps')):>4}  "
                f"crc {_fmt(m['crc_errors']):>4}  jitter p99 {_fmt(m['jitter_ms']['p99'])} ms"
            )
    else:
        lines.append("  no deadline misses, lost frames or CRC errors")
    unchecked = sorted(n for n, m in report["messages"].items() if m.get("crc_errors") is None
                       and m.get("crc"))
    if unchecked:
        lines.append(f"  CRC not checked ({len(unchecked)} messages): "
                     f"{report['messages'][unchecked[0]]['crc']}")
    for chain, wheels in report["chains"].items():
        p99 = "  ".join(f"{w} {_fmt(r['p99_us'], 0)}" for w, r in wheels.items())
        unmatched = sum(r["unmatched"] for r in wheels.values())
        lines.append(f"  {chain:<26} p99 us: {p99}  (unmatched {unmatched})")
    bl = report["bus_load"]
    if bl.get("busiest_channel") is not None:
        lines.append(
            f"  bus load ({bl['busiest_channel']}, worst-case stuffing): mean "
            f"{bl['mean_percent']:.1f} %, max {bl['max_percent']:.1f} % "
            f"of {bl['bitrate_bps'] // 1000} kbit/s"
        )
    for node, n in report["nodes"].items():
        ct = n.get("compute_time_us", {})
        states = "/".join(map(str, n.get("states_seen", []))) or "-"
        lines.append(
            f"  node {node:<10} compute p99 {_fmt(ct.get('p99'), 0)} us, deadline misses "
            f"{_fmt(n.get('deadline_misses_last'))}, states {states}, "
            f"{fault_text(n.get('faults', {}))}"
        )
    return "\n".join(lines)


def markdown_report(report: dict[str, Any], *, title: str) -> str:
    """The report as Markdown tables."""
    out = [
        f"# Timing report: {title}",
        "",
        f"- frames: {report['frames_total']} (unknown {report['unknown_frames']} = "
        f"{100 * report.get('unknown_share', 0.0):.1f} %, error frames "
        f"{report['error_frames']}, CAN FD {report.get('fd_frames', 0)})",
        f"- duration: {report['duration_s']:.3f} s",
        f"- log complete: {report['log']['closed_cleanly']}",
    ]
    src = source_line(report)
    if src:
        out.append(f"- {src}")
    for bus, d in report.get("dbc", {}).items():
        out.append(f"- DBC ({'every channel' if bus == '*' else bus}): {d['path']}")
    out += [f"- **warning**: {w}" for w in report.get("warnings", [])]
    out += [
        "",
        "## Messages",
        "",
        "Periods against the DBC's GenMsgCycleTime; gaps: inter-arrivals over "
        f"{report['config'].get('gap_factor', 1.5)} periods; deadline misses: receive "
        f"deadlines ({report['config']['deadline_factor']} periods after a frame, then one "
        "per period) that passed without a frame; lost and counter gaps from the alive "
        "counter; `-`: the DBC names no such signal.",
        "",
        "| message | count | nominal ms | period p50 ms | p99 ms | max ms | jitter p50 ms "
        "| jitter p99 ms | jitter max ms | gaps | deadline misses | lost | counter gaps "
        "| CRC err |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for name, m in sorted(report["messages"].items()):
        pm, jm = m["period_ms"], m["jitter_ms"]
        out.append(
            f"| {name} | {m['count']} | {_fmt(m['nominal_period_ms'], 0)} | "
            f"{_fmt(pm.get('p50'), 3)} | {_fmt(pm.get('p99'), 3)} | {_fmt(pm['max'], 3)} | "
            f"{_fmt(jm['p50'], 3)} | {_fmt(jm['p99'], 3)} | {_fmt(jm['max'], 3)} | "
            f"{_fmt(m.get('gaps'))} | {_fmt(m['deadline_misses'])} | "
            f"{_fmt(m['lost_frames'])} | {_fmt(m['counter_gaps'])} | {_fmt(m['crc_errors'])} |"
        )
    if report.get("unknown_ids"):
        top = sorted(report["unknown_ids"].items(), key=lambda kv: -kv[1])[:10]
        out += ["", "Unknown ids (most frames first): "
                + ", ".join(f"{k} ({v})" for k, v in top)]
    if report["nodes"]:
        out += [
            "",
            "`Status_<NODE>` is a 500 ms heartbeat on each node's wall clock (no event "
            "chain depends on it); the plant sends its own (WHEEL_x, BODY) between control "
            "cycles, so their period varies by a few 20 ms cycles. In lockstep runs periods "
            "are wall time of virtual-time cycles and say nothing about real-time behaviour.",
        ]
    out += [
        "",
        "## Event chains (latency, us)",
        "",
        "| chain | instance | count | unmatched | p50 | p99 | max |",
        "|---|---|---:|---:|---:|---:|---:|",
    ]
    for chain, wheels in report["chains"].items():
        for w, r in wheels.items():
            out.append(
                f"| {chain} | {w} | {r['count']} | {r['unmatched']} | {_fmt(r['p50_us'], 0)} "
                f"| {_fmt(r['p99_us'], 0)} | {_fmt(r['max_us'], 0)} |"
            )
    skipped: dict[str, list[str]] = {}
    for sk in report.get("chains_skipped", []):
        skipped.setdefault(sk["chain"], []).append(f"{sk['instance']}: {sk['reason']}")
    if skipped:
        out += ["", "Not measured: " + "; ".join(
            f"{chain} ({', '.join(items)})" for chain, items in skipped.items()) + "."]
    out += schedule_lines(report.get("schedule", {}))
    bl = report["bus_load"]
    out += ["", "## Bus load", ""]
    for ch, c in bl.get("channels", {}).items():
        rate = f"{c['bitrate_bps'] // 1000} kbit/s" if "bitrate_bps" in c else ""
        if c.get("data_bitrate_bps"):
            rate += f", FD data {c['data_bitrate_bps'] // 1000} kbit/s"
        out.append(
            f"- {ch}: mean {c['mean_percent']:.2f} %, max {c['max_percent']:.2f} % "
            f"(unstuffed mean {c['mean_percent_unstuffed']:.2f} %), "
            f"{c['frames_per_s']:.0f} frames/s at {rate} ({c.get('bitrate_source', '')})"
        )
    if report["nodes"]:
        out += [
            "",
            "## Nodes",
            "",
            "| node | compute p50 us | p99 us | max us | deadline misses | states | faults |",
            "|---|---:|---:|---:|---:|---|---|",
        ]
        for node, n in report["nodes"].items():
            ct = n.get("compute_time_us", {})
            out.append(
                f"| {node} | {_fmt(ct.get('p50'), 0)} | {_fmt(ct.get('p99'), 0)} | "
                f"{_fmt(ct.get('max'), 0)} | {_fmt(n.get('deadline_misses_last'))} | "
                f"{', '.join(map(str, n.get('states_seen', [])))} | "
                f"{fault_text(n.get('faults', {}))} |"
            )
    return "\n".join(out) + "\n"


def schedule_lines(sched: dict[str, Any]) -> list[str]:
    """The slot table: each message's slot in the period and the frames outside it."""
    if not sched.get("slots"):
        return ["", "## Schedule (slots in the period)", "",
                sched.get("note", "no control-rate messages")] if sched else []
    out = ["", f"## Schedule (slots in the {sched['period_ms']} ms period, phase from "
           f"{sched['reference']})", "",
           f"Frames outside their slot: {sched['total_misses']}.", "",
           "| message | slot ms | sent on | frames | misses (early/late) | offset p50 ms "
           "| p99 ms | max ms |", "|---|---|---|---:|---:|---:|---:|---:|"]
    for name, s in sched["slots"].items():
        if not s["frames"]:
            continue
        o = s["offset_ms"]
        out.append(f"| {name} | [{s['start_ms']:g}, {s['end_ms']:g}) | {s['trigger']} | "
                   f"{s['frames']} | {s['misses']} ({s['early']}/{s['late']}) | "
                   f"{_fmt(o['p50'], 2)} | {_fmt(o['p99'], 2)} | {_fmt(o['max'], 2)} |")
    return out


# -- plots ---------------------------------------------------------------------------


def _group_of(message: str) -> str:
    """Plot group of a message: its name without the wheel / node suffix."""
    base = message.split("@", 1)[0]
    return re.sub(r"(_(FR|FL|RR|RL|CENTER|CENTRAL|BODY|LOCAL_\w+|WHEEL_\w+))$", "", base)


def write_plots(result: TimingResult, directory: Path) -> list[Path]:
    """Write the PNG plots; returns their paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    directory.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    groups: dict[str, list[str]] = {}
    for name in sorted(result.inter_arrival_ms):
        groups.setdefault(_group_of(name), []).append(name)
    for group, names in groups.items():
        fig, ax = plt.subplots(figsize=(7, 4))
        for name in names:
            dt = result.inter_arrival_ms[name]
            if dt.size:
                ax.hist(dt, bins=100, histtype="step", label=name)
        ax.set_xlabel("inter-arrival time [ms]")
        ax.set_ylabel("frames")
        ax.set_yscale("log")
        ax.set_title(f"Period jitter: {group}")
        if ax.has_data():
            ax.legend(fontsize="small")
        written.append(save_figure(fig, directory / f"period_{group}.png"))
    for chain, wheels in result.chain_latency_us.items():
        fig, ax = plt.subplots(figsize=(7, 4))
        for wheel, lat in wheels.items():
            if lat.size:
                ax.hist(lat, bins=100, histtype="step", label=wheel)
        ax.set_xlabel("latency [us]")
        ax.set_ylabel("events")
        ax.set_title(f"Latency: {chain}")
        if ax.has_data():
            ax.legend(fontsize="small")
        written.append(save_figure(fig, directory / f"latency_{chain}.png"))
    if result.bus_load_series:
        fig, ax = plt.subplots(figsize=(7, 4))
        window = result.report["bus_load"]["window_s"]
        for ch, series in result.bus_load_series.items():
            ax.plot(np.arange(series.size) * window, series, label=str(ch))
        ax.set_xlabel("time from log start [s]")
        ax.set_ylabel(f"bus load [% of {result.report['bus_load']['bitrate_bps'] // 1000} kbit/s]")
        ax.set_title("Bus load (worst-case bit stuffing)")
        ax.legend(fontsize="small")
        written.append(save_figure(fig, directory / "bus_load.png"))
    return written


def save_figure(fig: Any, path: Path) -> Path:
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
