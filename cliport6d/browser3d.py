"""The episode pages' 3D view of a decision step: the fused point cloud with each predicted and each
oracle keypoint drawn as a gripper frame (``stepNN_scene3d.json``, :mod:`cliport6d.scene3d`).

Drawn in the page by plotly.js (WebGL ``scatter3d``) from the bundle that the ``plotly`` package
ships, copied once beside ``index.html`` as ``plotly.min.js``: the pages open from ``file://`` and
load nothing from a network. Each view is a ``<div class="scene3d">`` whose ``data-predicted`` /
``data-oracle`` give its keypoint counts and whose ``data-rendered`` becomes ``yes`` once plotly
has drawn it.
"""

from __future__ import annotations

import html
import json
from pathlib import Path

PLOTLY_FILE = "plotly.min.js"
SCENE_GLOB = "step*_scene3d.json"

# One function per page: the cloud as coloured dots, then per agent the keypoints (numbered, red
# where the gripper closes, green where it opens; predicted diamonds, oracle circles) and their
# TCP axes (x red, y green, z blue: along the fingers), the oracle's thinner.
_DRAW = """
function cliport6dScene(id, s) {
  const rgb = c => "rgb(" + c.join(",") + ")";
  const col = (a, i) => a.map(p => p[i]);
  const traces = [{type: "scatter3d", mode: "markers", name: "point cloud", x: col(s.points, 0),
    y: col(s.points, 1), z: col(s.points, 2), marker: {size: 1.5, color: s.colors.map(rgb)}, hoverinfo: "skip"}];
  const axes = ["rgb(220,30,30)", "rgb(30,170,30)", "rgb(30,60,230)"];
  for (const [who, symbol, width] of [["predicted", "diamond", 6], ["oracle", "circle", 3]]) {
    const kps = s.keypoints[who];
    if (!kps.length) continue;
    traces.push({type: "scatter3d", mode: "markers+text", name: who + " keypoints", x: kps.map(k => k.position[0]),
      y: kps.map(k => k.position[1]), z: kps.map(k => k.position[2]), text: kps.map((k, i) => String(i + 1)),
      marker: {size: 5, symbol: symbol, color: kps.map(k => k.gripper >= 0.5 ? "rgb(217,26,26)" : "rgb(26,191,51)")}});
    for (let a = 0; a < 3; a++) {
      const x = [], y = [], z = [];
      for (const k of kps) { x.push(k.position[0], k.axes[a][0], null); y.push(k.position[1], k.axes[a][1], null);
                             z.push(k.position[2], k.axes[a][2], null); }
      traces.push({type: "scatter3d", mode: "lines", name: who + " " + "xyz"[a] + " axes", x: x, y: y, z: z,
        line: {color: axes[a], width: width}, hoverinfo: "skip"});
    }
  }
  const el = document.getElementById(id);
  Plotly.newPlot(el, traces, {margin: {l: 0, r: 0, t: 0, b: 0}, scene: {aspectmode: "data"}, showlegend: true})
    .then(() => { el.dataset.rendered = "yes"; }, e => { el.dataset.rendered = "failed: " + e; });
}
"""


def head(plotly_href: str) -> list[str]:
    """The page-head lines a page with 3D views needs (``plotly_href``: the bundle from the page)."""
    return [f'<script src="{html.escape(plotly_href, quote=True)}"></script>', f"<script>{_DRAW}</script>"]


def scene_html(path: Path, element_id: str, step: int) -> str:
    """The 3D view of the step record at ``path``, with a caption that counts its keypoints."""
    record = json.loads(path.read_text())
    n_pred, n_oracle = (len(record["keypoints"][k]) for k in ("predicted", "oracle"))
    data = json.dumps(record, separators=(",", ":")).replace("</", "<\\/")  # no "</script>" inside the script
    caption = (f"step {step} in 3D: {n_pred} predicted keypoints (diamonds, thick axes), {n_oracle} oracle keypoints "
               f"(circles, thin axes); red dots close the gripper, green open it; axes x red, y green, z blue along "
               f"the fingers. Drag to turn, scroll to zoom.")
    return (f'<div class="scene3d" id="{element_id}" data-predicted="{n_pred}" data-oracle="{n_oracle}" '
            f'style="width:720px;height:540px;border:1px solid #ddd"></div>'
            f'<p class="scene3d-caption">{html.escape(caption)}</p>'
            f'<script>cliport6dScene("{element_id}", {data});</script>')


def write_plotly(out_dir: Path) -> Path:
    """plotly's JavaScript bundle as ``out_dir/plotly.min.js`` (rewritten only when it differs)."""
    from plotly.offline import get_plotlyjs

    from cliport6d.io import write_text_atomic

    path = Path(out_dir) / PLOTLY_FILE
    js = get_plotlyjs()
    if not path.is_file() or path.stat().st_size != len(js.encode()):
        write_text_atomic(path, js)
    return path
