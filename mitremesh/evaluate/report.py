"""A self-contained HTML report of an evaluation (layer 8).

Every picture is embedded as a base64 PNG, the style sheet is inline and there is no
script, so the one file can be mailed, archived or opened offline. Contents: the metrics
table (initial vs evaluated mesh), per-view PSNR, for a few held-out views the photo, both
renders and per-pixel error heat maps with their colour scale, and the loss curve and the
vertex count of the refinement run when its ``stats.json`` is known.

:func:`screenshot` renders a report with headless Chromium (used by the tests).
"""

from __future__ import annotations

import base64
import html
import io
import json
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np

from ..atomic import write_text_atomic

CHROMIUM_NAMES = ("chromium", "chromium-browser", "google-chrome", "chrome")
_CSS = """
body{font-family:sans-serif;margin:24px;color:#222;background:#fff}
h1{font-size:22px;margin:0 0 4px} h2{font-size:17px;margin:26px 0 8px;border-bottom:1px solid #ccc}
.meta{color:#666;font-size:12px}
table{border-collapse:collapse;font-size:13px}
td,th{border:1px solid #ccc;padding:3px 9px;text-align:right}
th{background:#f0f0f0} td.k,th.k{text-align:left}
.better{color:#0a7a2a;font-weight:bold} .worse{color:#b00020}
.row{display:flex;gap:6px;align-items:flex-start;margin-bottom:10px}
figure{margin:0;text-align:center;font-size:11px}
figure img{width:192px;image-rendering:pixelated;border:1px solid #ddd}
figure img.plot{width:576px;image-rendering:auto;border:1px solid #ddd}
.plots{display:flex;gap:10px;flex-wrap:wrap}
.bar img{width:256px;height:14px;border:1px solid #ddd}
pre{font-size:11px;background:#f7f7f7;padding:8px;overflow:auto}
"""


def png_bytes(image: np.ndarray) -> bytes:
    """PNG of an (H, W, 3) float image in [0, 1] (RGB) or uint8 image."""
    import cv2

    img = np.asarray(image)
    if img.dtype != np.uint8:
        img = (np.clip(img, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)
    if img.ndim == 3:
        img = img[..., ::-1]  # RGB -> BGR for OpenCV
    ok, buf = cv2.imencode(".png", img)
    if not ok:
        raise RuntimeError("PNG encoding failed")
    return buf.tobytes()


def data_uri(png: bytes) -> str:
    return "data:image/png;base64," + base64.b64encode(png).decode("ascii")


def error_map(render: np.ndarray, photo: np.ndarray, vmax: float = 0.25) -> np.ndarray:
    """(H, W, 3) uint8 RGB heat map of the per-pixel mean absolute error, 0..``vmax``."""
    import cv2

    err = np.abs(np.asarray(render, np.float64) - np.asarray(photo, np.float64)).mean(axis=-1)
    level = (np.clip(err / vmax, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)
    return cv2.applyColorMap(level, cv2.COLORMAP_INFERNO)[..., ::-1]


def colour_bar(width: int = 256, height: int = 14) -> np.ndarray:
    """(height, width, 3) uint8 RGB strip of the heat-map colour scale (low left)."""
    import cv2

    ramp = np.tile(np.linspace(0, 255, width).astype(np.uint8), (height, 1))
    return cv2.applyColorMap(ramp, cv2.COLORMAP_INFERNO)[..., ::-1]


def _figure_png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    import matplotlib.pyplot as plt

    plt.close(fig)
    return buf.getvalue()


def loss_plot(stats: dict) -> bytes | None:
    """PNG of every loss term per step (log scale), or None when ``stats`` has no steps."""
    steps = stats.get("steps") or []
    if not steps:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 3.2))
    x = [s["step"] for s in steps]
    for k in sorted({k for s in steps for k in s if k != "step"}):
        y = np.array([s.get(k, np.nan) for s in steps], dtype=float)
        ax.plot(x, np.where(y > 0, y, np.nan), label=k, lw=1.2 if k == "total" else 0.8)
    ax.set_yscale("log")
    ax.set_xlabel("step")
    ax.set_ylabel("loss")
    ax.set_title("loss terms")
    ax.legend(fontsize=7, ncol=3)
    fig.tight_layout()
    return _figure_png(fig)


def vertex_plot(stats: dict) -> bytes | None:
    """PNG of the vertex count over the steps (``stats["vertices"]`` = [[step, V], ...])."""
    pts = stats.get("vertices") or []
    if not pts:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x, y = zip(*pts)
    fig, ax = plt.subplots(figsize=(6.4, 3.2))
    ax.step(x, y, where="post", color="#3465a4")
    ax.plot(x, y, "o", ms=3, color="#3465a4")
    ax.set_xlabel("step")
    ax.set_ylabel("vertices")
    ax.set_title("vertex count")
    fig.tight_layout()
    return _figure_png(fig)


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.4g}" if np.isfinite(v) else str(v)
    return html.escape(str(v))


def _metric_rows(rows: list[tuple[str, object, object, bool | None]]) -> str:
    """Table rows (name, initial, evaluated, higher_is_better) with the better one marked."""
    out = ["<tr><th class=k>metric</th><th>initial</th><th>evaluated</th></tr>"]
    for name, a, b, higher in rows:
        cls = ""
        if higher is not None and isinstance(a, int | float) and isinstance(b, int | float):
            if a != b:
                cls = "better" if (b > a) == higher else "worse"
        out.append(
            f"<tr><td class=k>{html.escape(name)}</td><td>{_fmt(a) if a is not None else '–'}"
            f"</td><td class={cls or 'n'}>{_fmt(b)}</td></tr>"
        )
    return "<table>" + "".join(out) + "</table>"


def _figure(png: bytes, caption: str) -> str:
    return f'<figure><img src="{data_uri(png)}"><figcaption>{html.escape(caption)}</figcaption></figure>'


def build_html(
    title: str,
    meta: dict,
    metric_rows: list,
    per_view: list[dict],
    panels: list[dict],
    plots: dict[str, bytes | None],
    error_max: float,
    details: dict | None = None,
) -> str:
    """The report page.

    Args:
        title: page heading.
        meta: key -> value lines under the heading (paths, counts).
        metric_rows: (name, initial, evaluated, higher_is_better) rows.
        per_view: dicts with ``view``, ``name`` and metric columns.
        panels: dicts with ``name`` and images ``photo``, ``initial``, ``refined``,
            ``err_initial``, ``err_refined`` (any may be missing).
        plots: caption -> PNG bytes (None entries are skipped).
        error_max: error at the top of the heat-map scale (shown in the legend).
        details: shown as pretty JSON at the end (e.g. the evaluation config).
    """
    parts = [f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{html.escape(title)}"]
    parts.append(f"</title><style>{_CSS}</style></head><body><h1>{html.escape(title)}</h1>")
    parts.append("<div class=meta>")
    parts += [f"{html.escape(str(k))}: {_fmt(v)}<br>" for k, v in meta.items()]
    parts.append("</div><h2>Metrics</h2>" + _metric_rows(metric_rows))
    if per_view:
        cols = [k for k in per_view[0] if k not in ("view", "name")]
        head = "".join(f"<th>{html.escape(c)}</th>" for c in cols)
        parts.append(f"<h2>Held-out views</h2><table><tr><th class=k>view</th>{head}</tr>")
        for r in per_view:
            cells = "".join(f"<td>{_fmt(r.get(c, ''))}</td>" for c in cols)
            parts.append(f"<tr><td class=k>{html.escape(str(r.get('name', r['view'])))}</td>")
            parts.append(cells + "</tr>")
        parts.append("</table>")
    if panels:
        parts.append("<h2>Renders and error maps</h2>")
        parts.append(
            f"<div class=bar>error |render − photo| (mean over RGB): 0 "
            f'<img src="{data_uri(png_bytes(colour_bar()))}"> {error_max:g}</div><br>'
        )
        labels = [
            ("photo", "photo"),
            ("initial", "initial"),
            ("refined", "evaluated"),
            ("err_initial", "error initial"),
            ("err_refined", "error evaluated"),
        ]
        for p in panels:
            figs = [
                _figure(png_bytes(p[key]), f"{p['name']}: {label}")
                for key, label in labels
                if p.get(key) is not None
            ]
            parts.append("<div class=row>" + "".join(figs) + "</div>")
    shown = {k: v for k, v in plots.items() if v is not None}
    if shown:
        parts.append("<h2>Refinement run</h2><div class=plots>")
        for caption, png in shown.items():
            parts.append(
                f'<figure><img class=plot src="{data_uri(png)}">'
                f"<figcaption>{html.escape(caption)}</figcaption></figure>"
            )
        parts.append("</div>")
    if details:
        parts.append("<h2>Settings</h2><pre>" + html.escape(json.dumps(details, indent=1)))
        parts.append("</pre>")
    parts.append("</body></html>")
    return "\n".join(parts)


def write_html(path: str | os.PathLike, page: str) -> None:
    write_text_atomic(path, page)


def find_chromium() -> str | None:
    """Path of a Chromium/Chrome binary on PATH (or ``$CHROMIUM``), else None."""
    env = os.environ.get("CHROMIUM")
    if env and shutil.which(env):
        return shutil.which(env)
    for name in CHROMIUM_NAMES:
        found = shutil.which(name)
        if found:
            return found
    return None


def screenshot(
    html_path: str | os.PathLike,
    png_path: str | os.PathLike,
    width: int = 1280,
    height: int = 2400,
    chromium: str | None = None,
    timeout: float = 120.0,
) -> Path:
    """Render ``html_path`` with headless Chromium into ``png_path``.

    Raises:
        FileNotFoundError: no Chromium binary (install Debian's ``chromium`` package).
        RuntimeError: Chromium failed or wrote no file (its stderr is in the message).
    """
    exe = chromium or find_chromium()
    if exe is None:
        raise FileNotFoundError(2, "no chromium binary on PATH (apt-get install chromium)")
    png_path = Path(png_path).resolve()
    png_path.unlink(missing_ok=True)
    cmd = [
        exe,
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--hide-scrollbars",
        "--no-first-run",
        "--disable-dev-shm-usage",
        f"--window-size={width},{height}",
        f"--screenshot={png_path}",
        Path(html_path).resolve().as_uri(),
    ]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    if not png_path.is_file():
        raise RuntimeError(f"chromium wrote no screenshot (exit {r.returncode}): {r.stderr[-800:]}")
    return png_path
