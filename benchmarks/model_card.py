"""Write a model folder's MODEL_CARD.md from what the project's commands measured, nothing typed by hand.

Inputs, each the output of a command (the card prints those commands back):
* the model folder (``config.yaml``, ``normalisation.json``, weight files) and, with ``--run``, the training run
  folder (``metrics.csv``, ``git_revision.txt``, ``config.yaml``);
* ``--bench-val`` / ``--bench-test``: ``hybrid-tio bench model --split val|test`` JSON;
* ``--sensitivity``: ``hybrid-tio study sensitivity`` JSON (``sensitivity.json``);
* ``--test-table``: a Markdown table from ``hybrid-tio report`` (end2end, graph and the baselines);
* ``--commands``: a text file with the exact commands run, printed verbatim;
* ``--training-from``: an earlier card of the same weights, whose training section and training revision are
  copied verbatim (a recalibration of shipped weights, when their training run folder is no longer on the machine;
  those figures were measured by that run).

    python benchmarks/model_card.py --model models/compact --run runs/s/train2/run --bench-val V.json \\
        --bench-test T.json --sensitivity S/sensitivity.json --commands C.txt --out models/compact/MODEL_CARD.md

Only measured values appear; a section whose input is not given is left out.
"""
from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

from hybrid_tio.core import atomic
from hybrid_tio.learned.bundle import load_bundle
from hybrid_tio.learned.info import model_info


def _mb(path: Path) -> str:
    return f"{path.stat().st_size / 1e6:.1f} MB"


TRAINING_TITLE = "## Training (`metrics.csv` of the run)"
CODE_ROW = "| code | training run at git revision "


def earlier_training(card: Path) -> tuple[str, list[str]]:
    """From an earlier card: the training revision text of its header row and its training section's lines (up to
    the next section). A card without either is a ``ValueError`` naming it."""
    lines = card.read_text().splitlines()
    code = [ln for ln in lines if ln.startswith(CODE_ROW)]
    if not code or TRAINING_TITLE not in lines:
        raise ValueError(f"{card}: no training revision row or no '{TRAINING_TITLE}' section")
    start = lines.index(TRAINING_TITLE)
    end = next((i for i in range(start + 1, len(lines)) if lines[i].startswith("## ")), len(lines))
    revision = code[0][len(CODE_ROW):].split(" (one per invocation")[0]
    return revision, lines[start:end]


def header(model: Path, run: Path | None, revision: str | None = None) -> list[str]:
    """The card's title and facts; the training revision from ``run``'s ``git_revision.txt``, or ``revision``."""
    cfg, _, norm = load_bundle(model)
    info = model_info(cfg.model)
    rev_file = run / "git_revision.txt" if run else None
    lines = rev_file.read_text().splitlines() if rev_file and rev_file.is_file() else ["?"]
    revision = revision or ", ".join(f"`{line}`" for line in lines)
    files = [f"`{p.name}` ({_mb(p)})" for p in sorted(model.glob("*.safetensors"))]
    return [
        f"# DeepTIO {cfg.model.preset} ({cfg.model.variant})",
        "",
        "| | |",
        "|---|---|",
        f"| files | {', '.join(files)}, `config.yaml`, `normalisation.json` |",
        f"| input | thermal pairs {cfg.model.width}x{cfg.model.height} px, thermal normalisation "
        f"`{norm.thermal_mode}`; {cfg.model.imu_samples} IMU samples per pair + dt |",
        f"| pairs | target {cfg.data.target_fps:g} pairs/s (stride = round(camera rate / target)) |",
        f"| parameters | {info['params']:,}; {info['gflop_per_frame']:.3f} GFLOP per pair; imu_skip "
        f"{cfg.model.imu_skip}" + (f" (rotation gated: {cfg.model.imu_skip_gate_rotation})" if cfg.model.imu_skip
                                   else "") + " |",
        f"{CODE_ROW}{revision} (one per invocation of the run) |",
        "",
    ]


def training(run: Path) -> list[str]:
    """Per stage: epochs, wall time, last training loss, last validation RMSE, samples/s. ``wall_s`` is per epoch,
    except in the flow stage (since the stage started: its last value is the stage's time)."""
    rows = list(csv.DictReader((run / "metrics.csv").open()))
    stages: dict[str, list[dict]] = {}
    for r in rows:
        stages.setdefault(r["stage"], []).append(r)
    out = [TRAINING_TITLE, "",
           "| stage | epochs | wall (s) | last train loss | val t RMSE (m) | val r RMSE (deg) "
           "| pairs/s |", "|---|---:|---:|---:|---:|---:|---:|"]
    total = 0.0
    for name, rs in stages.items():
        walls = [float(r["wall_s"]) for r in rs]
        wall = walls[-1] if name == "flow" else sum(walls)
        total += wall
        last = rs[-1]
        out.append(f"| {name} | {len(rs)} | {wall:.0f} | {float(last['train_loss']):.4g} "
                   f"| {last.get('val_t_rmse_m') or '-'} | {last.get('val_r_rmse_deg') or '-'} "
                   f"| {last.get('pairs_per_s') or '-'} |")
    out += ["", f"Training wall time, all stages: {total / 60:.1f} min (epochs with their validation passes; "
            "loading the suite and the final packaging come on top).", ""]
    checked = [r for r in rows if r.get("val_shuffled_thermal_t_ratio")]
    if checked:
        out += ["Validation image dependence during training (`image_dependence_every`: per-pair RMSE with the "
                "thermal frames shuffled in time / real; 1 = the images are ignored):", "",
                "| stage | epoch | val t RMSE (m) | val r RMSE (deg) | t ratio | r ratio |",
                "|---|---:|---:|---:|---:|---:|"]
        out += [f"| {r['stage']} | {int(r['epoch']) + 1} | {r['val_t_rmse_m']} | {r['val_r_rmse_deg']} "
                f"| {float(r['val_shuffled_thermal_t_ratio']):.3f} | {float(r['val_shuffled_thermal_r_ratio']):.3f} |"
                for r in checked]
        out.append("")
    return out


def calibration(model: Path) -> list[str]:
    cfg = load_bundle(model)[0]
    out = ["## Covariance calibration (validation split only; `hybrid-tio calibrate`)", "",
           f"Pooled scale (`cov_scale`, from training): {cfg.cov_scale:.4f}.", "",
           "| platform | axis sigma (rot xyz, trans xyz) | scale s* | criterion | pairs | sequences | graph_scale "
           "| graph ATE (m) per candidate |",
           "|---|---|---:|---|---:|---|---:|---|"]
    for name, c in sorted(cfg.calibration.items()):
        ates = "; ".join(f"{k}: {', '.join(f'{a:.3f}' for a in v)}" for k, v in c.graph_ate_m.items())
        axes = "-" if c.axis_sigma is None else " ".join(f"{v:.3g}" for v in c.axis_sigma)
        out.append(f"| {name} | {axes} | {c.scale:.4f} | {c.criterion} | {c.pairs} | {', '.join(c.sequences)} "
                   f"| {c.graph_scale:g} | {ates} |")
    return [*out, ""]


def bench(path: Path, title: str) -> list[str]:
    d = json.loads(path.read_text())
    out = [f"## {title} (`hybrid-tio bench model --split {d['split']}`: end2end, ATE after SE(3) alignment, "
           "RPE over 1 s, per-pair GTSAM covariances)", "",
           "| sequence | frames | path (m) | ATE (m) | ATE / path | shuffled-thermal ATE (m) | RPE (m) | RPE (deg) "
           "| ANEES/d | 95 % coverage |", "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for s in d["sequences"]:
        share = s["ate_rmse_m"] / s["path_length_m"] if s.get("path_length_m") else float("nan")
        out.append(f"| {s['name']} | {s['frames']} | {s['path_length_m']:.1f} | {s['ate_rmse_m']:.3f} "
                   f"| {100 * share:.1f} % | {s.get('ate_shuffled_m', float('nan')):.3f} | {s['rpe_trans_m']:.3f} "
                   f"| {s['rpe_rot_deg']:.2f} | {s['anees_over_d']:.2f} | {s['coverage95']:.2f} |")
    p = d.get("pooled", {})
    out += ["", f"Pooled: {p.get('pairs')} pairs, ANEES/d {p.get('anees_over_d', float('nan')):.3f}, 95 % coverage "
            f"{p.get('coverage95', float('nan')):.3f}; image dependence (shuffled / real ATE, geometric mean) "
            f"{d.get('image_dependence', float('nan')):.2f}.", ""]
    return out


def sensitivity(path: Path) -> list[str]:
    d = json.loads(path.read_text())
    out = ["## Input sensitivity (`hybrid-tio study sensitivity`)", "",
           f"Sequences: {', '.join(d['sequences'])}; perturbation seed {d['seed']}. Ratio = perturbed / real "
           "(geometric mean over sequences).", "",
           "| mode | case | ATE ratio | RPE trans ratio | RPE rot ratio |", "|---|---|---:|---:|---:|"]
    for r in d["summary"]:
        out.append(f"| {r['mode']} | {r['case']} | {r['ate_rmse_m_ratio']:.2f} | {r['rpe_trans_m_ratio']:.2f} "
                   f"| {r['rpe_rot_deg_ratio']:.2f} |")
    out += ["", "| sequence | mode | case | ATE (m) | path (m) | RPE (m) | RPE (deg) |",
            "|---|---|---|---:|---:|---:|---:|"]
    for r in d["runs"]:
        if r.get("status") != "ok":
            out.append(f"| {r['sequence']} | {r['mode']} | {r['case']} | {r.get('status')} | | | |")
            continue
        out.append(f"| {r['sequence']} | {r['mode']} | {r['case']} | {r['ate_rmse_m']:.3f} "
                   f"| {r['path_length_m']:.1f} | {r['rpe_trans_m']:.3f} | {r['rpe_rot_deg']:.2f} |")
    return [*out, ""]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", type=Path, required=True)
    ap.add_argument("--run", type=Path, default=None, help="training run folder (metrics.csv, git_revision.txt)")
    ap.add_argument("--bench-val", type=Path, default=None)
    ap.add_argument("--bench-test", type=Path, default=None)
    ap.add_argument("--sensitivity", type=Path, default=None)
    ap.add_argument("--test-table", type=Path, default=None, help="Markdown from hybrid-tio report")
    ap.add_argument("--commands", type=Path, default=None, help="text file: the exact commands, printed verbatim")
    ap.add_argument("--notes", type=Path, default=None, help="Markdown appended as it is (design notes, limits)")
    ap.add_argument("--training-from", type=Path, default=None,
                    help="earlier card of the same weights: copy its training section and revision (without --run)")
    ap.add_argument("--out", type=Path, required=True)
    a = ap.parse_args()
    if a.run and a.training_from:
        ap.error("--run and --training-from both give the training section: choose one")
    try:
        revision, earlier = earlier_training(a.training_from) if a.training_from else (None, [])
    except ValueError as exc:
        ap.error(str(exc))
    lines = header(a.model, a.run, revision)
    if a.commands:
        lines += ["## How it was made (exact commands)", "", "```", a.commands.read_text().strip(), "```", ""]
    if a.run:
        lines += training(a.run)
    lines += earlier
    lines += calibration(a.model)
    if a.bench_val:
        lines += bench(a.bench_val, "Validation split")
    if a.bench_test:
        lines += bench(a.bench_test, "Test split")
    if a.test_table:
        lines += ["## Test split, every mode (`hybrid-tio report`)", "", a.test_table.read_text().strip(), ""]
    if a.sensitivity:
        lines += sensitivity(a.sensitivity)
    if a.notes:
        lines += [a.notes.read_text().strip(), ""]
    atomic.write_text(a.out, "\n".join(lines))
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
