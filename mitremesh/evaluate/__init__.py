"""Evaluation harness (layer 8): DTU protocol, scaled Chamfer, held-out rendering metrics,
HTML reports and batch runs.

- :mod:`.dtu` — the official DTU protocol (ObsMask, plane, 0.2 mm, 20 mm cap).
- :mod:`.dtc` — Chamfer distance with a physical scale and unit.
- :mod:`.harness` — :func:`evaluate_mesh`: metrics JSON + HTML report of one mesh.
- :mod:`.report` — the self-contained HTML report and its pictures.
- :mod:`.batch` — many refine (+ eval) jobs from a TOML manifest, local processes or Ray.
"""
