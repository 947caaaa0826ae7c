"""``report.md`` of an experiment: tables of results next to the thesis's published figures.

The thesis (Moroncelli et al., ANTS 2024; brief section 2) reports: APE RMSE 0.234 m with loop
closures vs 0.867 m dead reckoning; more than 1.5 m RMSE with one Byzantine robot unsecured;
peaks above 16 m with five; a flat RMSE when secured; Byzantine reputation 0. The report puts
each next to what this run measured, says whether it holds, and gives the targets of the
experiment issue (secured within 1.2x of 0 Byzantines; unsecured with one Byzantine at least
3x worse; zero validated Byzantine loop closures except chance triangles between Byzantines).
"""

from __future__ import annotations

import statistics
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from bftslam.experiment.figures import MODE_ORDER
from bftslam.experiment.runner import SuiteResult
from bftslam.experiment.suite import Suite

Row = Mapping[str, Any]

THESIS = {
    "secured_rmse": 0.234,
    "deadreckoning_rmse": 0.867,
    "unsecured_1_byzantine_rmse": 1.5,
    "unsecured_5_byzantine_peak": 16.0,
}


def _values(rows: Sequence[Row], key: str, **where: Any) -> list[float]:
    return [
        float(r[key])
        for r in rows
        if r.get("error") is None
        and r.get(key) is not None
        and all(r.get(k) == v for k, v in where.items())
    ]


def _mean(values: Sequence[float]) -> float | None:
    return statistics.fmean(values) if values else None


def _fmt(value: float | None, spec: str = ".3f") -> str:
    return "–" if value is None else format(value, spec)


def _mean_std(values: Sequence[float]) -> str:
    if not values:
        return "–"
    if len(values) == 1:
        return f"{values[0]:.3f}"
    return f"{statistics.fmean(values):.3f} ± {statistics.stdev(values):.3f}"


def _modes(rows: Sequence[Row]) -> list[str]:
    """The modes present in ``rows``, in ``MODE_ORDER``."""
    return [m for m in MODE_ORDER if any(r["mode"] == m for r in rows)]


def _rmse_coverage(rows: Sequence[Row], mode: str, **where: Any) -> str:
    """``RMSE mean ± std (coverage)`` of ``mode``: an RMSE only counts next to its coverage."""
    rmse = _mean_std(_values(rows, "rmse", mode=mode, **where))
    coverage = _mean(_values(rows, "coverage", mode=mode, **where))
    return rmse if coverage is None else f"{rmse} ({coverage:.0%})"


def _table(header: Sequence[str], body: Sequence[Sequence[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(row) + " |" for row in body]
    return [*lines, ""]


def write_report(suite: Suite, result: SuiteResult, figures: Sequence[Path], out: Path) -> Path:
    """Write ``out/report.md``; return its path."""
    rows = result.rows
    lines = [f"# Experiment `{suite.name}`", "", suite.description, ""]
    seeds = sorted({r["seed"] for r in rows})
    ilc = sorted({bool(r["initial_loop_closures"]) for r in rows})
    command = " ".join(["bftslam", "experiment", *sys.argv[2:]]) if len(sys.argv) > 1 else ""
    lines += [
        f"- command: `{command or 'bftslam experiment ' + suite.name}`",
        f"- runs: {len({_run_key(r) for r in rows})} simulations, seeds "
        f"{seeds[0] if seeds else '–'}..{seeds[-1] if seeds else '–'}, "
        f"{len(result.failures)} failed, "
        f"{result.wall_s:.0f} s wall in all",
        f"- CPU: {_suite_cpu(rows):.0f} s over all runs (the floor of the wall time on "
        f"N cores is that / N)",
        "- initial artificial loop closures (honest robot -> robot 0): "
        + ("used" if ilc == [True] else "not used" if ilc == [False] else "mixed"),
        "- every map is robot 0's (always honest); RMSE is the APE over the honest robots it "
        "mapped after one joint SE(2) alignment; coverage is the share of honest keyframes in "
        "that map. Modes share one simulation per seed (the ledger does not depend on the mode).",
        "",
    ]
    for run_id, seed, error in result.failures:
        lines.append(f"- FAILED `{run_id}` (seed {seed}): {error}")
    if result.failures:
        lines.append("")
    byz = [r for r in rows if r.get("study") == "byzantine"]
    if byz:
        lines += _byzantine_section(byz)
    levels = [r for r in rows if r.get("study") == "security_levels"]
    if levels:
        lines += _levels_section(levels)
    collusion = [r for r in rows if r.get("study") == "collusion"]
    if collusion:
        lines += _collusion_section(collusion, "Collusion (colluders close triangles together)")
    chance = [r for r in rows if r.get("study") == "chance"]
    if chance:
        lines += _collusion_section(
            chance, "Chance triangles (independent attackers whose offsets cancel)"
        )
    attacks = [r for r in rows if r.get("study") == "attacks"]
    if attacks:
        lines += _attacks_section(attacks)
    near_gate = [r for r in rows if r.get("study") == "near_gate"]
    if near_gate:
        lines += _attacks_section(near_gate, "Near-gate offsets (hardest to tell from noise)")
    scale = [r for r in rows if r.get("study") == "scale"]
    if scale:
        lines += _scale_section(scale)
    for study in sorted({str(r.get("study")) for r in rows} - _REPORTED_STUDIES):
        # Any other study (a dataset replay, a user's grid): one row per attack, every mode.
        lines += _attacks_section([r for r in rows if r.get("study") == study], f"`{study}`")
    if figures:
        lines += ["## Figures", ""]
        lines += [f"![{p.stem}](figures/{p.name})" for p in figures]
        lines.append("")
    path = out / "report.md"
    path.write_text("\n".join(lines))
    return path


_REPORTED_STUDIES = {
    "byzantine",
    "security_levels",
    "collusion",
    "chance",
    "attacks",
    "near_gate",
    "scale",
}
"""Studies with a section of their own; every other study gets the per-attack table."""


def _suite_cpu(rows: Sequence[Row]) -> float:
    """CPU seconds of every run (each run's rows repeat its CPU time once per mode)."""
    per_run = {_run_key(r): float(r.get("cpu_s") or 0.0) for r in rows}
    return sum(per_run.values())


def _run_key(r: Row) -> tuple[Any, ...]:
    return (r["study"], r["robots"], r["byzantine"], r["attack"], r["threshold"], r["seed"])


def _byzantine_section(rows: Sequence[Row]) -> list[str]:
    modes = [m for m in MODE_ORDER if any(r["mode"] == m for r in rows)]
    counts = sorted({int(r["byzantine"]) for r in rows})
    attacks = sorted({r["attack"] for r in rows if r["attack"] != "none"})
    lines = ["## RMSE against Byzantine robots", ""]
    for attack in attacks:
        lines.append(
            f"### attack `{attack}` (APE RMSE of honest robots, m, mean ± std over seeds, "
            "with the share of honest keyframes in the map)"
        )
        lines.append("")
        body = []
        for c in counts:
            att = "none" if c == 0 else attack
            cells = [_rmse_coverage(rows, m, byzantine=c, attack=att) for m in modes]
            cov = _mean(_values(rows, "coverage", mode="secured", byzantine=c, attack=att))
            share = _mean(_values(rows, "approved_share", mode="secured", byzantine=c, attack=att))
            bv = _values(rows, "byzantine_validated", mode="secured", byzantine=c, attack=att)
            bm = _values(rows, "byzantine_validated_multi", mode="secured", byzantine=c, attack=att)
            bh = _values(
                rows, "byzantine_validated_harmful", mode="secured", byzantine=c, attack=att
            )
            rep = _values(rows, "byzantine_reputation", mode="secured", byzantine=c, attack=att)
            body.append(
                [
                    str(c),
                    *cells,
                    _fmt(cov, ".1%"),
                    _fmt(share, ".1%"),
                    f"{int(sum(bv))} ({int(sum(bm))}, {int(sum(bh))})" if bv else "–",
                    f"{int(sum(rep))}" if rep else "–",
                ]
            )
        lines += _table(
            [
                "Byzantine",
                *modes,
                "coverage (secured)",
                "approved share",
                "Byzantine validated (in chance triangles, harmful)",
                "Byzantine reputation",
            ],
            body,
        )
    lines += _thesis_comparison(rows, counts, attacks)
    return lines


def _thesis_comparison(
    rows: Sequence[Row], counts: Sequence[int], attacks: Sequence[str]
) -> list[str]:
    secured0 = _mean(_values(rows, "rmse", mode="secured", byzantine=0))
    dead = _mean(_values(rows, "rmse", mode="deadreckoning", byzantine=0))
    unsec1 = _mean(_values(rows, "rmse", mode="unsecured", byzantine=1))
    top = max(counts) if counts else 0
    peak = max(_values(rows, "max", mode="unsecured", byzantine=top), default=None)
    secured_ratios = [
        (
            c,
            a,
            (_mean(_values(rows, "rmse", mode="secured", byzantine=c, attack=a)) or 0.0) / secured0,
        )
        for c in counts
        if c > 0
        for a in attacks
        if secured0
    ]
    worst = max(secured_ratios, key=lambda t: t[2], default=None)
    rep = sum(_values(rows, "byzantine_reputation", mode="secured"))
    bv = sum(_values(rows, "byzantine_validated", mode="secured"))
    bm = sum(_values(rows, "byzantine_validated_multi", mode="secured"))
    bh = sum(_values(rows, "byzantine_validated_harmful", mode="secured"))
    bhn = sum(_values(rows, "byzantine_validated_harmful_not_chance", mode="secured"))

    def verdict(ok: bool | None) -> str:
        return "–" if ok is None else ("holds" if ok else "differs")

    body = [
        [
            "RMSE with loop closures (secured, 0 Byzantine)",
            f"{THESIS['secured_rmse']:.3f} m",
            _fmt(secured0) + " m",
            verdict(None if secured0 is None else secured0 <= THESIS["secured_rmse"]),
        ],
        [
            "RMSE dead reckoning",
            f"{THESIS['deadreckoning_rmse']:.3f} m",
            _fmt(dead) + " m",
            verdict(
                None
                if dead is None
                else abs(dead - THESIS["deadreckoning_rmse"]) / THESIS["deadreckoning_rmse"] < 0.25
            ),
        ],
        [
            "RMSE unsecured, 1 Byzantine",
            "> 1.5 m",
            _fmt(unsec1) + " m",
            verdict(None if unsec1 is None else unsec1 > THESIS["unsecured_1_byzantine_rmse"]),
        ],
        [
            f"peak APE unsecured, {top} Byzantine",
            "> 16 m",
            _fmt(peak, ".1f") + " m",
            verdict(None if peak is None else peak > THESIS["unsecured_5_byzantine_peak"]),
        ],
        [
            "secured RMSE flat (worst ratio to 0 Byzantine, target <= 1.2)",
            "flat",
            "–" if worst is None else f"{worst[2]:.2f}x ({worst[0]} Byzantine, {worst[1]})",
            verdict(None if worst is None else worst[2] <= 1.2),
        ],
        [
            "unsecured, 1 Byzantine vs secured, 0 (target >= 3x)",
            "–",
            "–" if not (unsec1 and secured0) else f"{unsec1 / secured0:.1f}x",
            verdict(None if not (unsec1 and secured0) else unsec1 / secured0 >= 3),
        ],
        ["Byzantine reputation (secured, all runs)", "0", f"{int(rep)}", verdict(rep == 0)],
        [
            "validated Byzantine loop closures (secured): in chance triangles, harmful",
            "–",
            f"{int(bv)}: {int(bm)}, {int(bh)}",
            verdict(None),
        ],
        [
            "harmful validated Byzantine loop closures outside chance triangles (target 0)",
            "–",
            f"{int(bhn)}",
            verdict(bhn == 0),
        ],
    ]
    lines = ["## Against the thesis", ""]
    lines += _table(["claim", "thesis", "bftslam", ""], body)
    notes = []
    if secured0 is not None and secured0 < THESIS["secured_rmse"]:
        notes.append(
            f"Secured RMSE without Byzantines ({secured0:.3f} m) beats the thesis's "
            f"{THESIS['secured_rmse']} m; our front end re-anchors a scene at every visit, "
            "which gives many more loop closures than first-visit anchors (docs/simulator.md)."
        )
    if peak is not None and peak <= THESIS["unsecured_5_byzantine_peak"]:
        notes.append(
            f"The unsecured peak APE with {top} Byzantines ({peak:.1f} m) stays below the "
            "thesis's 16 m."
        )
    if bv > bm:
        notes.append(
            f"{int(bv - bm)} validated Byzantine loop closures closed a triangle with honest "
            "measurements: see the per-attack tables for where."
        )
    return [*lines, *(f"- {n}" for n in notes), ""] if notes else lines


def _levels_section(rows: Sequence[Row]) -> list[str]:
    totals: dict[int, int] = {}
    for r in rows:
        for level, count in (r.get("security_levels") or {}).items():
            totals[int(level)] = totals.get(int(level), 0) + int(count)
    whole = sum(totals.values())
    lines = ["## Security levels (radio range 5 m, no Byzantines)", ""]
    if not whole:
        return [*lines, "No validated loop closures.", ""]
    body = [[str(lv), str(totals[lv]), f"{totals[lv] / whole:.1%}"] for lv in sorted(totals)]
    return lines + _table(["security level", "validated loop closures", "share"], body)


def _attacks_section(rows: Sequence[Row], title: str = "Every attack") -> list[str]:
    lines = [f"## {title} (RMSE with coverage, every mode)", ""]
    modes = _modes(rows)
    body = []
    for attack in sorted({r["attack"] for r in rows}):
        c = sorted({int(r["byzantine"]) for r in rows if r["attack"] == attack})[0]
        where = {"attack": attack, "byzantine": c}
        bv = _values(rows, "byzantine_validated", mode="secured", **where)
        bh = _values(rows, "byzantine_validated_harmful", mode="secured", **where)
        agree = _values(rows, "heads_agree", mode="secured", **where)
        body.append(
            [
                f"`{attack}`",
                str(c),
                *(_rmse_coverage(rows, m, **where) for m in modes),
                _fmt(_mean(_values(rows, "validated", mode="secured", **where)), ".0f"),
                f"{int(sum(bv))} ({int(sum(bh))})" if bv else "–",
                f"{sum(agree):.0f}/{len(agree)}" if agree else "–",
            ]
        )
    return lines + _table(
        [
            "attack",
            "Byzantine",
            *(f"RMSE {m}" for m in modes),
            "validated",
            "Byzantine validated (harmful)",
            "heads agree",
        ],
        body,
    )


def _collusion_section(rows: Sequence[Row], title: str) -> list[str]:
    lines = [f"## {title}", ""]
    modes = _modes(rows)
    body = []
    for attack in sorted({r["attack"] for r in rows}):
        for c in sorted({int(r["byzantine"]) for r in rows if r["attack"] == attack}):
            for t in sorted({int(r["threshold"]) for r in rows}):
                where = {"attack": attack, "byzantine": c, "threshold": t}
                bv = _values(rows, "byzantine_validated", mode="secured", **where)
                bh = _values(rows, "byzantine_validated_harmful", mode="secured", **where)
                body.append(
                    [
                        attack,
                        str(c),
                        str(t),
                        f"{_mean(bv):.1f} ({_mean(bh) or 0:.1f})" if bv else "–",
                        *(_rmse_coverage(rows, m, **where) for m in modes),
                        _fmt(_mean(_values(rows, "validated", mode="secured", **where)), ".0f"),
                    ]
                )
    lines += _table(
        [
            "attack",
            "Byzantine",
            "threshold",
            "Byzantine validated (harmful), mean",
            *(f"RMSE {m}" for m in modes),
            "validated",
        ],
        body,
    )
    secured = [r for r in rows if r["mode"] == "secured" and r.get("error") is None]
    for attack in sorted({r["attack"] for r in secured}):
        for c in sorted({int(r["byzantine"]) for r in secured if r["attack"] == attack}):
            harmful_by_threshold = {
                t: [
                    r.get("byzantine_validated_harmful") or 0
                    for r in secured
                    if r["attack"] == attack and r["byzantine"] == c and r["threshold"] == t
                ]
                for t in sorted({int(r["threshold"]) for r in secured})
            }
            stopping = [t for t, v in harmful_by_threshold.items() if v and not any(v)]
            verdict = (
                f"no harmful Byzantine loop closure validated in any seed from threshold "
                f"{stopping[0]}"
                if stopping
                else "not stopped by any threshold tried"
            )
            lines.append(f"- `{attack}`, {c} Byzantine robots: {verdict}")
    return [*lines, ""]


def _scale_section(rows: Sequence[Row]) -> list[str]:
    lines = ["## Scale (tiled arena, constant density)", ""]
    modes = _modes(rows)
    body = []
    for n in sorted({int(r["robots"]) for r in rows}):
        body.append(
            [
                str(n),
                *(_rmse_coverage(rows, m, robots=n) for m in modes),
                _fmt(_mean(_values(rows, "validated", mode="secured", robots=n)), ".0f"),
                _fmt(_mean(_values(rows, "byzantine_validated", mode="secured", robots=n)), ".0f"),
                _fmt(_mean(_values(rows, "sim_wall_s", robots=n)), ".1f"),
            ]
        )
    return lines + _table(
        [
            "robots",
            *(f"RMSE {m}" for m in modes),
            "validated",
            "Byzantine validated",
            "sim wall (s)",
        ],
        body,
    )


def publish(report: Path, figures: Sequence[Path], document: Path, suite: str) -> Path:
    """Put ``report`` (and its figures) into ``document`` as the section of ``suite``.

    The section lives between ``<!-- suite:NAME -->`` and ``<!-- /suite:NAME -->`` markers and
    replaces the previous one; figures are copied to ``<document folder>/results/NAME/`` and
    their links rewritten. Other sections and any text outside markers are kept.
    """
    import shutil

    folder = document.parent / "results" / suite
    folder.mkdir(parents=True, exist_ok=True)
    for figure in figures:
        shutil.copyfile(figure, folder / figure.name)
    body = report.read_text().replace("](figures/", f"](results/{suite}/")
    body = body.replace("# Experiment `", "## Experiment `", 1).replace("\n## ", "\n### ")
    start, end = f"<!-- suite:{suite} -->", f"<!-- /suite:{suite} -->"
    section = f"{start}\n{body.strip()}\n{end}"
    text = document.read_text() if document.exists() else "# Results\n"
    if start in text and end in text:
        head, rest = text.split(start, 1)
        text = head + section + rest.split(end, 1)[1]
    else:
        text = text.rstrip() + "\n\n" + section + "\n"
    document.write_text(text)
    return document
