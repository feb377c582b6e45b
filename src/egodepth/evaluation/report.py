"""Markdown tables in the layout of the paper's Table 1 (depth) and Table 2 (pose)."""

from __future__ import annotations

from collections.abc import Mapping

DEPTH_COLUMNS = (
    ("abs_rel", "Abs Rel"),
    ("sq_rel", "Sq Rel"),
    ("rmse", "RMSE"),
    ("rmse_log", "RMSE log"),
    ("a1", "δ < 1.25"),
    ("a2", "δ < 1.25²"),
    ("a3", "δ < 1.25³"),
)


def depth_table(rows: Mapping[str, Mapping[str, float]], supervision: str = "No") -> str:
    """Table 1: one row per method (name -> metrics dict with abs_rel ... a3)."""
    head = "| Method | Supervision | " + " | ".join(t for _, t in DEPTH_COLUMNS) + " |"
    sep = "|" + "---|" * (len(DEPTH_COLUMNS) + 2)
    lines = [
        "| | | Error metric (lower is better) | | | | Accuracy metric (higher is better) | | |",
        sep,
        head,
    ]
    for name, m in rows.items():
        cells = [f"{m[k]:.3f}" if k in m else "–" for k, _ in DEPTH_COLUMNS]
        lines.append(f"| {name} | {supervision} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def pose_table(
    rows: Mapping[str, Mapping[str, tuple[float, float]]], sequences: list[str] | None = None
) -> str:
    """Table 2: one row per method (name -> {sequence: (mean, std)}), snippet ATE in metres,
    "mean ± std", sequences as columns."""
    if sequences is None:
        sequences = sorted({s for r in rows.values() for s in r})
    lines = [
        "| Method | " + " | ".join(f"Seq. {s}" for s in sequences) + " |",
        "|---|" + "---|" * len(sequences),
    ]
    for name, r in rows.items():
        cells = [f"{r[s][0]:.4f} ± {r[s][1]:.4f}" if s in r else "–" for s in sequences]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def trajectory_table(rows: Mapping[str, Mapping[str, float]]) -> str:
    """Full-trajectory metrics: one row per sequence (or method) -> TrajectoryResult dict."""
    cols = (
        ("ate_rmse", "ATE RMSE (m, Sim(3))"),
        ("rpe_trans_rmse", "RPE trans (m/frame)"),
        ("rpe_rot_rmse", "RPE rot (°/frame)"),
        ("t_err", "t_err (%)"),
        ("r_err", "r_err (°/100 m)"),
    )
    lines = ["| | " + " | ".join(t for _, t in cols) + " |", "|---|" + "---|" * len(cols)]
    for name, m in rows.items():
        lines.append(f"| {name} | " + " | ".join(f"{m[k]:.4f}" for k, _ in cols) + " |")
    return "\n".join(lines)


def json_safe(obj):
    """NaN / inf -> None, recursively, so metrics.json is strict JSON."""
    import math

    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    return obj


class Document:
    """A report written once as Markdown and once as standalone HTML (demo, reproduce).

    Blocks are kept as data (heading, text, markdown table, image) so the two renderings
    cannot drift apart. Image paths are stored relative to the report's folder.
    """

    def __init__(self, title: str) -> None:
        self.title = title
        self.blocks: list[tuple[str, str]] = []

    def heading(self, text: str) -> None:
        self.blocks.append(("h2", text))

    def text(self, text: str) -> None:
        self.blocks.append(("p", text))

    def table(self, markdown: str) -> None:
        self.blocks.append(("table", markdown))

    def image(self, rel_path: str, caption: str = "") -> None:
        self.blocks.append(("img", f"{rel_path}\n{caption}"))

    def markdown(self) -> str:
        out = [f"# {self.title}", ""]
        for kind, body in self.blocks:
            if kind == "h2":
                out += [f"## {body}", ""]
            elif kind == "img":
                path, caption = body.split("\n", 1)
                out += [f"![{caption}]({path})", ""]
            else:
                out += [body, ""]
        return "\n".join(out)

    def html(self) -> str:
        from html import escape

        out = [
            "<!doctype html><html><head><meta charset='utf-8'>",
            f"<title>{escape(self.title)}</title><style>",
            "body{font-family:sans-serif;max-width:1100px;margin:2em auto;line-height:1.4}",
            "table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #bbb;",
            "padding:3px 8px;text-align:right}td:first-child{text-align:left}",
            "img{max-width:100%}</style></head><body>",
            f"<h1>{escape(self.title)}</h1>",
        ]
        for kind, body in self.blocks:
            if kind == "h2":
                out.append(f"<h2>{escape(body)}</h2>")
            elif kind == "p":
                out.append(f"<p>{escape(body)}</p>")
            elif kind == "img":
                path, caption = body.split("\n", 1)
                out.append(f"<figure><img src='{escape(path)}'><figcaption>{escape(caption)}"
                           "</figcaption></figure>")
            else:
                out.append(_markdown_table_to_html(body))
        out.append("</body></html>")
        return "\n".join(out)

    def write(self, folder) -> tuple:
        from pathlib import Path

        folder = Path(folder)
        md, html = folder / "report.md", folder / "report.html"
        md.write_text(self.markdown() + "\n")
        html.write_text(self.html() + "\n")
        return md, html


def _markdown_table_to_html(md: str) -> str:
    """Rows above the |---| separator become header cells."""
    from html import escape

    out, tag = ["<table>"], "th"
    for line in md.strip().splitlines():
        cells = line.strip().strip("|").split("|")
        if all(set(c.strip()) <= set("-:") for c in cells):
            tag = "td"
            continue
        out.append("<tr>" + "".join(f"<{tag}>{escape(c.strip())}</{tag}>" for c in cells) + "</tr>")
    out.append("</table>")
    return "\n".join(out)
