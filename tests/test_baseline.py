"""Mitsuba's own recipe as a baseline (issue #12): fair sample counts, gradients of several
views reach the LargeSteps latents, ``mitremesh refine --method largesteps`` end to end."""

from __future__ import annotations

import json

import numpy as np
import pytest

from mitremesh.cli import main
from mitremesh.config import ConfigError, LargeStepsConfig


@pytest.fixture(scope="module")
def tiny_scene(tmp_path_factory):
    from mitremesh.scenegen import SceneConfig, make_scene

    out = tmp_path_factory.mktemp("band32")
    meta = make_scene("band", out, SceneConfig(views=12, resolution=32, spp=4))
    return out, meta


def test_render_spp_keeps_the_integrators_own_counts(mi):
    from mitremesh.optimize.baseline import RENDER_SPP, integrator_dict

    integ = mi.load_dict(integrator_dict(LargeStepsConfig(spp=3, spp_silhouette=2)))
    sampler_spp = 5
    counts = [
        integ.override_spp(getattr(integ, n), RENDER_SPP, sampler_spp)
        for n in ("sppc", "sppp", "sppi")
    ]
    assert counts == [3, 2, 0]
    # what mi.render(spp=N > 0) would have run instead: N for the continuous and silhouette
    # passes, so the baseline must not pass one
    assert [integ.override_spp(getattr(integ, n), 4, sampler_spp) for n in ("sppc", "sppp")] == [
        4,
        4,
    ]


def test_gradients_of_several_views_all_reach_the_latents(tiny_scene, mi):
    """Accumulated on a detached leaf and pushed through the solve once, the latent gradient
    of two views is the mean of the two single-view gradients (same seeds)."""
    import drjit as dr

    from mitremesh.io.meshes import load_mesh
    from mitremesh.optimize import baseline
    from mitremesh.pipeline import load_capture

    out, meta = tiny_scene
    cap = load_capture(out)
    init = load_mesh(out / meta["init_mesh"])
    cfg = LargeStepsConfig()
    st = baseline._build(cap, init, cfg, list(cap.train_ids))

    def latent_grad(views):
        baseline._accumulate(st, views, 0, cfg)
        g = dr.grad(st.opt["u"]).numpy().copy()
        dr.set_grad(st.opt["u"], 0)
        dr.set_grad(st.opt_c["c"], 0)
        return g

    a, b = cap.train_ids[1], cap.train_ids[2]
    ga, gb, both = latent_grad([a]), latent_grad([b]), latent_grad([a, b])
    assert np.abs(ga).max() > 0 and np.abs(gb).max() > 0
    np.testing.assert_allclose(2 * both, ga + gb, atol=1e-5 * np.abs(ga + gb).max())
    # only the first view reaching the latents would give ga / 2
    assert np.abs(2 * both - ga).max() > 0.1 * np.abs(gb).max()


def test_cli_largesteps_improves_the_initial_mesh(tiny_scene, tmp_path, capsys):
    out, meta = tiny_scene
    run = tmp_path / "ls"
    argv = ["refine", "--method", "largesteps", "--capture", str(out)]
    argv += ["--mesh", str(out / meta["init_mesh"]), "--gt", str(out / meta["gt_mesh"])]
    argv += ["--out", str(run), "--iterations", "12", "--quiet"]
    assert main(argv) == 0, capsys.readouterr().err
    for name in ("refined.ply", "stats.json", "config.toml", "before_after.png", "loss.png"):
        assert (run / name).is_file(), name
    stats = json.loads((run / "stats.json").read_text())
    s = stats["summary"]
    assert s["cd_refined"] < 0.8 * s["cd_init"], s
    assert s["psnr_refined"] > s["psnr_init"] + 1.0, s
    assert stats["integrator"]["sppi"] == 0 and stats["render_spp"] == 0
    assert stats["iterations_done"] == 12 and s["vertices"] == s["vertices_init"]
    assert "[LargeStepsConfig]" not in (run / "config.toml").read_text()
    assert "lambda_ = 25.0" in (run / "config.toml").read_text()


@pytest.mark.parametrize(
    "flag", ["--no-remesh", "--deterministic", "--resume", "--background white"]
)
def test_cli_largesteps_refuses_mitremesh_only_options(tiny_scene, tmp_path, capsys, flag):
    out, meta = tiny_scene
    argv = ["refine", "--method", "largesteps", "--capture", str(out)]
    argv += ["--mesh", str(out / meta["init_mesh"]), "--out", str(tmp_path / "x"), *flag.split()]
    flag = flag.split()[0]
    assert main(argv) == 2
    assert f"{flag} applies to --method mitremesh only" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


@pytest.mark.parametrize(
    "field, value, want",
    [("views_per_step", 0, "views_per_step: expected >= 1"), ("lambda_", 0.0, "lambda_")],
)
def test_largesteps_config_checks_its_values(field, value, want):
    with pytest.raises(ConfigError, match=want):
        LargeStepsConfig(**{field: value})
