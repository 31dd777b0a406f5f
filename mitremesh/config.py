"""Configuration: one dataclass per concern, named presets, TOML load/save (layer 0).

Concern-specific dataclasses live next to this helper code so that every layer can read
them without importing anything heavier than numpy. A config file is a serialized
dataclass: tables map to nested dataclasses, unknown keys are an error naming the key.
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
import sys
import types
import typing
from pathlib import Path
from typing import Any, ClassVar, Literal, TypeVar

from .atomic import write_text_atomic
from .errors import InputError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

T = TypeVar("T")


class ConfigError(InputError):
    """A configuration file or value is invalid (message names the file and key)."""


def to_dict(obj: Any) -> dict:
    """Nested dataclass -> plain dict (tuples become lists, None values are dropped)."""
    out = {}
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        if dataclasses.is_dataclass(v):
            v = to_dict(v)
        elif isinstance(v, tuple):
            v = list(v)
        if v is not None:
            out[f.name] = v
    return out


def from_dict(cls: type[T], data: dict, source: str = "config") -> T:
    """Plain dict -> dataclass ``cls``, recursively; unknown keys raise ConfigError."""
    if not isinstance(data, dict):
        raise ConfigError(
            f"{source}: expected a table for {cls.__name__}, got {type(data).__name__}"
        )
    hints = typing.get_type_hints(cls)
    names = {f.name: f for f in dataclasses.fields(cls)}
    retired = getattr(cls, "RETIRED", {})
    kwargs = {}
    for key, value in data.items():
        if key in retired and key not in names:
            default, hint = retired[key]
            if value != default:
                raise ConfigError(f"{source}: {key!r} is no longer a {cls.__name__} field: {hint}")
            continue  # the old default: nothing to carry (configs saved by older versions)
        if key not in names:
            raise ConfigError(
                f"{source}: unknown key {key!r} in [{cls.__name__}]; known: {sorted(names)}"
            )
        hint = hints[key]
        sub = _dataclass_of(hint)
        if sub is not None:
            kwargs[key] = from_dict(sub, value, f"{source}.{key}")
        else:
            kwargs[key] = _coerce(value, hint, f"{source}.{key}")
    try:
        return cls(**kwargs)
    except ConfigError as e:  # "<field>: expected ..." -> "<source>.<field>: expected ..."
        joined = "." if str(e).split(":")[0] in names else ": "
        raise ConfigError(f"{source}{joined}{e}") from None


def _dataclass_of(hint: Any) -> type | None:
    if dataclasses.is_dataclass(hint):
        return hint
    for arg in typing.get_args(hint):
        if dataclasses.is_dataclass(arg):
            return arg
    return None


def _coerce(value: Any, hint: Any, where: str) -> Any:
    """``value`` checked against (and converted to) type ``hint``; ConfigError names ``where``.

    Handles the hints used by the config dataclasses: bool/int/float/str, ``Literal[...]``
    (the allowed values are listed in the message), ``tuple[T, ...]`` and fixed-length
    ``tuple[A, B]`` (length and elements checked) and unions such as ``X | None``.
    """
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin is typing.Literal:
        if value not in args or isinstance(value, bool) != isinstance(args[0], bool):
            allowed = ", ".join(repr(a) for a in args)
            raise ConfigError(f"{where}: expected one of {allowed}, got {value!r}")
        return value
    if origin is tuple:
        return _coerce_tuple(value, args, where)
    if origin in (typing.Union, types.UnionType):
        arms = [a for a in args if a is not type(None)]
        errors = []
        for arm in arms:
            try:
                return _coerce(value, arm, where)
            except ConfigError as e:
                errors.append(str(e))
        raise ConfigError(errors[0] if len(errors) == 1 else f"{where}: unexpected {value!r}")
    if hint is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if hint in (int, float) and isinstance(value, bool):
        raise ConfigError(f"{where}: expected {hint.__name__}, got {value!r}")
    if hint in (int, float, str, bool) and not isinstance(value, hint):
        raise ConfigError(f"{where}: expected {hint.__name__}, got {value!r}")
    return value


def _coerce_tuple(value: Any, args: tuple, where: str) -> tuple:
    if not isinstance(value, list | tuple):
        raise ConfigError(f"{where}: expected a list, got {value!r}")
    if len(args) == 2 and args[1] is Ellipsis:
        elems = [args[0]] * len(value)
    else:
        elems = list(args)
        if len(value) != len(elems):
            raise ConfigError(f"{where}: expected a list of {len(elems)} values, got {len(value)}")
    return tuple(_coerce(v, t, f"{where}[{i}]") for i, (v, t) in enumerate(zip(value, elems)))


def dumps_toml(data: dict) -> str:
    import tomli_w

    return tomli_w.dumps(data)


def save(obj: Any, path: str | os.PathLike) -> None:
    """Write dataclass ``obj`` as TOML, atomically."""
    write_text_atomic(path, dumps_toml(to_dict(obj)))


def load(cls: type[T], path: str | os.PathLike) -> T:
    """Read a TOML file into dataclass ``cls`` (missing keys keep their defaults)."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: config file not found")
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{path}: invalid TOML: {e}") from None
    return from_dict(cls, data, str(path))


# ---------------------------------------------------------------------------------------
# Concern dataclasses. Lengths are in units of the scene size (bounding-box diagonal)
# unless a field says otherwise, so presets transfer between scenes.
#: a range rule: ">= 0", "> 0", "in [0, 1)", ... optionally followed by a note "(0 = off)"
_RULE = re.compile(
    r"(?:(?P<op>>=|>) (?P<lim>[-\d.e]+)"
    r"|in (?P<lb>[\[(])(?P<lo>[-\d.e]+), (?P<hi>[-\d.e]+)(?P<rb>[\])]))( \(.+\))?"
)


def in_range(value: float, rule: str) -> bool:
    """True when the finite number ``value`` satisfies ``rule`` (see :func:`check_ranges`)."""
    m = _RULE.fullmatch(rule)
    if m is None:
        raise ValueError(f"bad range rule {rule!r}")
    if not math.isfinite(value):
        return False
    if m["op"]:
        lim = float(m["lim"])
        return value >= lim if m["op"] == ">=" else value > lim
    lo, hi = float(m["lo"]), float(m["hi"])
    above = value >= lo if m["lb"] == "[" else value > lo
    below = value <= hi if m["rb"] == "]" else value < hi
    return above and below


def check_ranges(obj: Any) -> None:
    """Check the numeric fields of dataclass ``obj`` against the rules of its ``RANGES``.

    ``RANGES`` maps a field to its one rule (``">= 1"``, ``"> 0"``, ``"in [0, 1)"``, each
    optionally followed by a note such as ``"(0 = off)"``), which the field's docstring
    states as "Allowed: <rule>.". Every value must also be finite (NaN and inf are
    refused); a tuple field's rule holds for each element. Values of other types are left
    to the type check of :func:`from_dict`.

    Raises:
        ConfigError: ``"<field>: expected <rule>, got <value>"`` for the first bad field.
    """
    for name, rule in getattr(type(obj), "RANGES", {}).items():
        value = getattr(obj, name)
        for v in value if isinstance(value, tuple) else (value,):
            if isinstance(v, int | float) and not isinstance(v, bool) and not in_range(v, rule):
                raise ConfigError(f"{name}: expected {rule}, got {value!r}")


# ---------------------------------------------------------------------------------------


@dataclasses.dataclass
class RenderConfig:
    """Differentiable rendering of vertex-coloured meshes.

    Attributes:
        variant: Mitsuba variant; None = the active one, else $MITREMESH_VARIANT or
            llvm_ad_rgb.
        spp: samples per pixel of the interior (primal/colour) pass. Allowed: >= 1.
        spp_silhouette: samples of the projective silhouette pass per pixel of projected
            silhouette length (the MeshRenderer's count; rounded up to a power of two, at
            least 256 per view); 0 = no visibility gradients, interior terms only. 2:
            at equal time on scripts/bench_render.py --quality (100k faces, 256^2) the
            position gradient's cosine to the reference is 0.9987 vs 0.9961 with 1 (and
            0.9917 for direct_projective), for no measurable time on a smooth mesh and
            +16 % per view on a noisy one (silhouette ~1.5x the image pixels).
            Allowed: >= 0 (0 = off).
        silhouette_sampling: "stratified" (samples spread evenly along the silhouette;
            lower variance at the same cost) or "independent".
        background: RGB returned where no surface is hit. Allowed: >= 0.
        capacity_growth: vertex/face buffers are padded to the next power of this factor so
            that size changes do not recompile kernels; 1.0 disables padding (exact sizes).
            Allowed: >= 1.
        normal_space: "world" or "camera" (OpenCV camera axes) for the rendered normals.
        bvh_slack_pixels: during refinement the BVH is rebuilt only once a vertex has moved
            this many pixels (at the initial mesh's depth) from where it was built; in
            between, the hits move onto their faces' current triangles and the silhouette
            visibility is traced on the BVH's positions (``MeshScene.update``). 0 = a
            rebuild every step. At 307k vertices 0.1 takes a step from 0.52 to 0.45 s; on
            the dense band run (105k vertices) 0.1 kept the Chamfer distance (0.000918
            against 0.000917) and 0.25 cost 1.5 % of it. Allowed: >= 0.
        bvh_slack_min_faces: meshes with fewer faces rebuild the BVH every step, whatever
            ``bvh_slack_pixels``: there a build costs less than the hit walk saves (the
            demo, 40k faces: 22-23 s either way, Chamfer 0.00086 with a build every step
            and 0.00089-0.00090 with the slack; DTU scan 65 at 400x300, 138k faces: 0.267
            and 0.264 s a step). Allowed: >= 0.
    """

    variant: str | None = None
    spp: int = 2
    spp_silhouette: int = 2
    silhouette_sampling: str = "stratified"
    background: tuple[float, float, float] = (0.0, 0.0, 0.0)
    capacity_growth: float = 1.25
    normal_space: Literal["world", "camera"] = "world"
    bvh_slack_pixels: float = 0.1
    bvh_slack_min_faces: int = 200_000

    RANGES: ClassVar[dict[str, str]] = {
        "spp": ">= 1",
        "bvh_slack_pixels": ">= 0",
        "bvh_slack_min_faces": ">= 0",
        "spp_silhouette": ">= 0 (0 = off)",
        "background": ">= 0",
        "capacity_growth": ">= 1",
    }

    def __post_init__(self) -> None:
        check_ranges(self)


@dataclasses.dataclass
class RemeshConfig:
    """Topology updates (DESIGN §5) and texture-based edge length control (§8).

    Attributes:
        epsilon: edge-length tolerance: lo = ref·(1-f)·(1-ε), hi = ref·(1-f)·(1+ε).
            Allowed: in [0, 1).
        flip_every: run edge flips on every m-th remesh call (0 = never).
            Allowed: >= 0 (0 = never).
        density_floor: lower bound of the factor (1-f), our deviation from the paper that
            stops fully textured regions from splitting forever. Allowed: in [0, 1].
        use_density: TELC on/off (off = f ≡ 0, the ablation).
        density_cos: weight each view's density by c = cos(vertex normal, direction to the
            camera) and average the views with weights c
            (:func:`mitremesh.density.vertex_density` ``normals``): a grazing view sees a
            surface's texture 1/c times denser than it is, which put vertices on surface
            seen only at grazing angles.
        max_vertices: hard cap on the vertex count (0 = unlimited).
            Allowed: >= 0 (0 = unlimited).
        shortest_prob: probability that a flagged face nominates its shortest edge.
            Allowed: in [0, 1].
        seed: RNG seed for nominations. Allowed: >= 0.
        max_growth: one remesh call may grow the vertex count at most by this factor
            (0 = unlimited); with TELC it stops textured regions from exploding at once.
            Allowed: >= 0 (0 = unlimited).
        spatial_order: end each remesh call by putting vertices and faces in Morton
            order (:func:`mitremesh.remesh.order.spatial_order`) so that neighbours stay
            near in memory; the geometry does not change. On a 311k-vertex mesh grown by
            remeshing (a loaded machine): the regularizers 0.59 -> 0.35 s, the remesh call
            3.2 -> 1.9 s, the topology rebuild 3.2 -> 1.7 s, the BVH update 1.17 -> 1.01 s.
    """

    epsilon: float = 0.5
    flip_every: int = 2
    density_floor: float = 0.2
    use_density: bool = True
    density_cos: bool = False
    max_vertices: int = 1_000_000
    shortest_prob: float = 0.8
    seed: int = 0
    max_growth: float = 2.0
    spatial_order: bool = True

    RANGES: ClassVar[dict[str, str]] = {
        "epsilon": "in [0, 1)",
        "flip_every": ">= 0 (0 = never)",
        "density_floor": "in [0, 1]",
        "max_vertices": ">= 0 (0 = unlimited)",
        "shortest_prob": "in [0, 1]",
        "seed": ">= 0",
        "max_growth": ">= 0 (0 = unlimited)",
    }

    def __post_init__(self) -> None:
        check_ranges(self)


@dataclasses.dataclass
class LossConfig:
    """Loss weights (DESIGN §7): L = λ_rgb·L_rgb + λ_geo·L_geo + λ_reg·L_reg (+ λ_mask·L_mask).

    Attributes:
        w_rgb: λ_rgb; 0 disables the photometric loss (ablation "w/o RGB"). Allowed: >= 0.
        w_geo: λ_geo on |n - n̂|₁ + |d - d̂|₁ against the initial mesh's pseudo-GT maps;
            0 disables it (ablation "w/o GEO"). Depth is divided by the scene diagonal.
            Allowed: >= 0.
        w_reg: λ_reg on mean ‖Lv‖² + mean ‖N_f - N̄_f‖²; the Laplacian term is divided by
            the squared mean edge length so the weight does not depend on the scene scale.
            Allowed: >= 0.
        w_mask: weight of the silhouette term mean |alpha - mask| where masks exist.
            Allowed: >= 0.
        ssim_weight: share of (1 - SSIM) in L_rgb (the rest is L1). Allowed: in [0, 1].
        w_normal_consistency: relative weight of the normal-consistency part of L_reg.
            Allowed: >= 0.
        rgb_mask_erode: pixels by which the mask is eroded for the photometric loss, so
            anti-aliased silhouette pixels (darkened by the background) do not pull the
            colours of grazing surfaces dark; the silhouette itself is fitted by w_mask.
            Allowed: >= 0.
        geo_trust_px: (depth, normal) pixel scales h of the pseudo-GT terms' trust. The
            pseudo-GT maps are the initial mesh's own, so each term's weight is
            w_geo / (1 + (e / h)²), e the initial mesh's median silhouette error against
            the masks in pixels (:func:`mitremesh.optimize.views.pseudo_gt_trust`; logged,
            and in stats.json as ``pseudo_gt``); h 0 or no masks keeps w_geo. A coarse
            mesh's depth held the surface at its errors, its normals less so (its error is
            smooth): 24 views 128², 150 steps, coarse start (e 1.2-1.8 px), full weight ->
            these scales: band Chamfer 0.00181 -> 0.00131, bumpy 0.00131 -> 0.00107, cup
            0.00798 -> 0.00651 (erosion 0, depth off, normals at full weight: band 0.00180,
            cup 0.00592); a good start (e 0.2-0.3 px, about the GT mesh's own) keeps most
            of it (band 0.00102 -> 0.00101, cup -5.8 % -> -4.6 %), while without the terms
            the good band reached 0.00136 and the good cup got worse than its start.
            Silhouettes do not show a concavity's error: a visual hull fits its masks and
            keeps the full weight. Allowed: >= 0.
        geo_fade: (start, end) shares of the steps: both pseudo-GT weights are full until
            ``start``, fall linearly to 0 at ``end`` and stay 0 after it ((1, 1) = full
            weight throughout). An L1 term pulls with the same force at any distance, so
            at full weight it held even a good start at its own errors where the photos
            resolve better. Band, 24 views 256², good start (TSDF of noisy depth), 1000
            steps, one run each, full weight -> (0.5, 1): the dtc limits' 105k vertices
            Chamfer 0.00093 -> 0.00047, the pixel floor's 33.7k 0.00079 -> 0.00045
            (without the terms 0.00030 and 0.00036). 24 views 128², 300 steps, full ->
            (0.5, 1) / (0, 0.5): good start band -66.9 -> -68.6 / -66.1 %, bumpy -58.0 ->
            -63.3 / -65.3 %, cup -6.4 -> -5.6 / +2.1 % (its runs spread -3.8 to
            -8.8 %; without the terms +4.5 %: its uniformly coloured inner wall needs them
            through the first half); coarse start band 0.00128 -> 0.00096 / 0.00089, bumpy
            0.00098 -> 0.00091 / 0.00089, cup 0.00793 -> 0.00800 / 0.00890. Stats.json
            records the fade's steps (``pseudo_gt["fade_steps"]``); start <= end.
            Allowed: in [0, 1].
        trust_px: in a training view without a mask, how far (pixels of the images
            refined) the surface may grow beyond the initial mesh's rendered silhouette
            (:mod:`mitremesh.optimize.trust`): the photometric loss stops there and the
            coverage beyond is penalised with a weight ramping from 0 to ``w_mask`` over
            the next ``trust_px`` pixels. Without it a textured background is fitted by
            growing the surface into it: DTU scan 65 without masks at 200x150, 300 steps,
            visual-hull start, its bounding-box diagonal grew 15 % (12 % of the vertices
            over 2 % of the diagonal from the initial surface, onto the table) with 0 and
            -0.02 % with 3, held-out masked PSNR 23.72 and 23.58 dB. 0 = off; views with
            masks are unaffected. Allowed: >= 0 (0 = off).
    """

    w_rgb: float = 3.0
    w_geo: float = 0.1
    w_reg: float = 0.3
    w_mask: float = 1.0
    ssim_weight: float = 0.2
    w_normal_consistency: float = 1.0
    rgb_mask_erode: int = 1
    geo_trust_px: tuple[float, float] = (0.5, 1.5)
    geo_fade: tuple[float, float] = (0.5, 1.0)
    trust_px: float = 3.0

    RANGES: ClassVar[dict[str, str]] = {
        "w_rgb": ">= 0",
        "w_geo": ">= 0",
        "w_reg": ">= 0",
        "w_mask": ">= 0",
        "ssim_weight": "in [0, 1]",
        "w_normal_consistency": ">= 0",
        "rgb_mask_erode": ">= 0",
        "geo_trust_px": ">= 0",
        "geo_fade": "in [0, 1]",
        "trust_px": ">= 0 (0 = off)",
    }

    def __post_init__(self) -> None:
        t = self.geo_trust_px
        if isinstance(t, tuple) and len(t) != 2:
            raise ConfigError(f"geo_trust_px: expected (depth, normal) >= 0, got {t}")
        f = self.geo_fade
        if not (isinstance(f, tuple) and len(f) == 2 and f[0] <= f[1]):
            raise ConfigError(f"geo_fade: expected (start, end) with start <= end, got {f}")
        check_ranges(self)


@dataclasses.dataclass
class OptimConfig:
    """Palfinger's adaptive vertex step plus Adam on colours (DESIGN §6).

    Attributes:
        lr: position step in units of each vertex's reference edge length. Allowed: > 0.
        lr_ramp: steps over which lr ramps up linearly from 0. Allowed: >= 0.
        betas: EMA factors (β1, β2) of the first and second gradient moments.
            Allowed: in [0, 1).
        nu_ref: target speed ν_ref of the edge-length controller. Allowed: >= 0.
        gain: controller gain of ref_len ← ref_len·(1 + gain·(ν − ν_ref)); 0 holds the
            reference edge length at its initial value (the default: with the smoothed
            step the speed ν no longer measures convergence; Palfinger uses 0.2). Allowed: >= 0.
        w_lap: weight of Palfinger's ν-scaled Laplacian smoothing term added to the
            gradient, in a scene scaled to a unit bounding-box diagonal (so it holds for
            any units; 0.17 equals the reference's 0.02 on our ~2.9-diagonal generated
            scenes). Off by default: the per-vertex step normalization turns this
            first-order term into full-size steps toward the 1-ring centroid wherever the
            photos constrain little, which shrinks curved, weakly textured surfaces (the
            cup's inner wall moved 0.005-0.01 inward on a good initial mesh); the
            Laplacian and normal-consistency losses (``loss.w_reg``) still smooth.
            Allowed: >= 0.
        smooth_lambda: λ of the (I + λL)⁻¹ smoothing (L the combinatorial Laplacian) of
            the normalized position step, as in LargeSteps (Nicolet et al. 2021); unitless,
            0 = off. With ``gain`` 0 (the edge length held at its initial value) λ = 10
            measured on the generated scenes (24 views 128², 300 steps): coarse start band
            Chamfer 0.0080 -> 0.0069, bumpy 0.0057 -> 0.0054, cup 0.0137 -> 0.0143-0.0152;
            good start band -16.2 -> -17.0 %, bumpy -11.5 -> -12.3 %, cup -0.7 -> -3.4 %;
            masked PSNR higher on five of the six. Allowed: >= 0.
        smooth_coarse_power: in the coarse phase (``coarse_until``) λ is ``smooth_lambda``
            times ``coarse_downscale`` to this power. 2 keeps the smoothing radius the same
            in pixels of each level (a coarse pixel spans ``coarse_downscale`` fine ones and
            λ is about the squared radius in edges), so the coarse phase moves the surface
            in broad, coherent steps: the parts the photos hardly constrain (a uniformly
            coloured inner wall) follow the constrained ones around them instead of
            keeping the initial mesh's offset; 0 uses ``smooth_lambda`` throughout.
            24 views 256², 300 steps, coarse start (coarse phase on), one run each,
            0 -> 2: cup Chamfer 0.00857 -> 0.00765 (its inner wall 0.0180 -> 0.0149 mean
            distance), band 0.00066 -> 0.00067, bumpy 0.00050 -> 0.00051; masked PSNR
            28.83 -> 28.41, 34.60 -> 34.57, 36.65 -> 36.66. A good start skips the coarse
            phase, so this applies to coarse starts only. Allowed: >= 0.
        smooth_gradient: also smooth the gradient with the same (I + λL)⁻¹ before the
            moments (LargeSteps' gradient in u = (I + λL)x). Measured with ``step_floor``
            0.05 (24 views 128², 150 steps, coarse start): band Chamfer 0.00743 -> 0.00540,
            bumpy 0.00609 -> 0.00531, cup 0.01396 -> 0.01345 (observed 0.01187 -> 0.01049);
            masked PSNR +0.3, +2.1, +0.0 dB.
        step_floor: floor of the per-vertex step normalization, as a fraction of the
            median RMS gradient over the vertices: a vertex whose gradient is far below
            the typical one (what smoothing leaks to surface no view sees) takes a step
            that small instead of a full-size one. 0 = the plain normalization. Allowed: >= 0.
        extend_unseen: the vertices no training view sees (visibility redone at each
            remesh) move with the seen surface around them: their step is the harmonic
            extension of their seen neighbours' steps
            (:class:`mitremesh.optimize.smoothing.HarmonicExtension`) plus ``unseen_own``
            times their own step normalized by the median RMS gradient of all vertices
            (their own gradient is the regularizers' and what the smoothing leaks). Off,
            the per-vertex normalization turns those small forces into full-size steps
            and the unseen part drifts. 24 views 128², coarse start (one run each, without
            ``position_ema``): cup (13 % of its initial vertices unseen) 150 steps Chamfer
            0.01006 -> 0.00821, 300 steps 0.0124 -> 0.00845; band (1.8 % unseen) 0.00191
            -> 0.00195, bumpy 0.00137 both ways (``unseen_own`` 0); good start cup 150
            steps -6.1 % -> -6.9 % (observed surface -10.0 % -> -11.3 %). Redoing the
            visibility at each remesh matters: with the initial mesh's, band 0.00204 vs
            0.00197 and cup 0.00792 vs 0.00730 (``unseen_own`` 0).
        unseen_own: that fraction, >= 0. 0 (pure extension: the unseen part keeps its
            shape) measured cup coarse 0.00730 but good start -2.9 %, as TSDF bowls
            closing unseen cavities are no longer smoothed; 0.03: 0.00791 / -4.7 %;
            0.3: 0.00859 / -5.2 %. Allowed: >= 0.
        clip: component-wise gradient clip at clip·|m1| (after the first step). Allowed: > 0.
        position_ema: factor β of the exponential moving average of the positions over
            the final learning-rate decay; the run returns that average (0 = the last
            iterate). It averages out the step noise that remains at the end: 24 views
            128², 150 steps, coarse start, band Chamfer 0.00195 -> 0.00182, bumpy 0.00137
            -> 0.00132, cup 0.00821 -> 0.00814, masked PSNR within 0.1 dB; good start cup
            -6.9 % -> -6.5 %. 0.97 gave band 0.00183. Allowed: in [0, 1).
        color_lr: Adam learning rate of the vertex colours. Slow enough that a misplaced
            colour edge is fixed by moving the surface, not by repainting it: 0.02 -> 0.005
            (24 views 128², 150 steps, coarse start, exact-distance Chamfer) cup 0.01155 ->
            0.01012 (its grazing-seen bottom 0.0200 -> 0.0133 mean distance; 0.0025: bottom
            0.0103 but PSNR -1.0 dB), band 0.00192 and bumpy 0.00137 unchanged, masked PSNR
            -0.1 / +0.2 / -0.0 dB; good start cup (300 steps) -3.7 % -> -6.2 %.
            Mitsuba's recipe uses the same 0.005. Allowed: >= 0.
        color_betas: Adam betas of the colours. Allowed: in [0, 1).
        decay_start: fraction of the iterations after which both learning rates decay
            linearly (1 = no decay); a quiet final phase removes step noise. Allowed: in [0, 1].
        decay_final: learning-rate factor reached at the last iteration. Allowed: in [0, 1].
    """

    lr: float = 0.3
    lr_ramp: int = 20
    betas: tuple[float, float] = (0.8, 0.8)
    nu_ref: float = 0.3
    gain: float = 0.0
    w_lap: float = 0.0
    smooth_lambda: float = 10.0
    smooth_coarse_power: float = 2.0
    smooth_gradient: bool = True
    step_floor: float = 0.05
    extend_unseen: bool = True
    unseen_own: float = 0.1
    position_ema: float = 0.9
    clip: float = 10.0
    color_lr: float = 0.005
    color_betas: tuple[float, float] = (0.9, 0.99)
    decay_start: float = 0.7
    decay_final: float = 0.1

    RANGES: ClassVar[dict[str, str]] = {
        "lr": "> 0",
        "lr_ramp": ">= 0",
        "betas": "in [0, 1)",
        "nu_ref": ">= 0",
        "gain": ">= 0",
        "w_lap": ">= 0",
        "smooth_lambda": ">= 0",
        "smooth_coarse_power": ">= 0",
        "step_floor": ">= 0",
        "unseen_own": ">= 0",
        "position_ema": "in [0, 1)",
        "clip": "> 0",
        "color_lr": ">= 0",
        "color_betas": "in [0, 1)",
        "decay_start": "in [0, 1]",
        "decay_final": "in [0, 1]",
    }

    def __post_init__(self) -> None:
        check_ranges(self)


@dataclasses.dataclass
class RefineConfig:
    """The whole refinement run (one table per concern in TOML).

    Attributes:
        iterations: optimization steps. Allowed: >= 1.
        views_per_step: views rendered per step (one BVH update serves them all). On the
            128² band scene (300 steps) 4 views gave Chamfer 0.0089 and held-out PSNR
            30.5 dB against 0.0137 and 28.6 dB with 1 view, for 1.4x the time. Allowed: >= 1.
        remesh_every: steps between remesh calls (k); 0 disables remeshing.
            Allowed: >= 0 (0 = off).
        remesh_in_decay: also remesh during the final learning-rate decay
            (``optim.decay_start``). Off, the last phase refines a fixed topology: a vertex
            a late split or collapse puts off the surface has time to return, and the
            phase's position average (``optim.position_ema``) spans one topology. 24 views
            128², 150 steps, coarse start, one run each: band Chamfer 0.00182 -> 0.00180,
            bumpy 0.00132 -> 0.00131, cup 0.00814 -> 0.00804, good start cup -6.5 % ->
            -6.6 %, with 30 % fewer remesh calls.
        edge_limits: (min, max) reference edge length as fractions of the initial mesh's
            bounding-box diagonal. Allowed: > 0.
        init_edge: initial reference edge length as a fraction of the diagonal (0 = the
            initial mesh's mean edge length, clamped to edge_limits). Allowed: >= 0.
        min_edge_pixels: lower bound of the reference edge length in pixels of the
            training views (the median footprint of a pixel on the mesh); edges much
            smaller than a pixel cannot be constrained by the photos. 0 disables it. It
            may lift the lower edge limit but never the upper one (a floor above
            ``edge_limits[1]`` pins the length there, with a warning); the active bounds
            are logged and written to stats.json (``edge_limits_active``). Allowed: >= 0.
        telc_min_pixels: texture density (TELC) shortens no edge below this many pixels of
            the training views (the footprint of ``min_edge_pixels``; 0 = only
            ``remesh.density_floor`` bounds it): a vertex colour finer than a pixel has
            nothing in the photos to fit, yet each such vertex costs every step. In
            stats.json as ``edge_limits_active["telc_min"]``. 24 views, 300 steps, 1 px
            against 0 (one run each): 128² coarse start band 0.00128 -> 0.00127 with
            16.3k -> 14.1k vertices, bumpy 0.00097 -> 0.00099 (33.0k -> 25.8k), cup 0.00657
            -> 0.00632 (30.6k -> 23.2k), good start band 0.00095 -> 0.00096, cup 0.01850 ->
            0.01852 (33.2k -> 24.5k), PSNR within 0.1 dB; at 256² the reference edge is
            2.6-3.2 px and texture seldom reaches 1 px (bumpy: 40k vertices and 0.00049 in
            the last round's run, 38.7k and 0.00049 with the bound). Allowed: >= 0.
        vertex_budget: the vertex count the photos can support, per square pixel of the
            initial mesh's surface as the training views see it (its area over the
            squared pixel footprint, :func:`mitremesh.optimize.limits.vertex_budget`):
            1 = about one vertex per photo pixel (edges of ~1.1 px). Splits stop at
            min(this, ``remesh.max_vertices``); the first time the cap holds a split back
            is logged, and stats.json records the cap and whether it was hit
            (``vertex_budget``). A capture loaded with ``--downscale 2`` has a quarter of
            the pixels and gets a quarter of the vertices. 0 = only ``max_vertices``. The
            pixel floor (``min_edge_pixels``) alone gives about 0.35 per px², which this
            cap leaves free; it holds runs with ``min_edge_pixels`` = 0 or a fine TELC
            bound (band 256², dtc limits kept: 0.5 gave 52.6k vertices and 1.0 105k with
            the same Chamfer, 0.00088 / 0.00090, 300 steps). Allowed: >= 0.
        runaway_vertices: stop the run (:mod:`mitremesh.optimize.guard`: one-line error,
            the last checkpoint kept) when the vertex count passes this times the larger of
            the initial count and the photos' one vertex per square pixel of the initial
            surface (``vertex_budget``'s ``surface_px``). Allowed: >= 0 (0 = off).
        runaway_bbox: stop the run when its bounding box reaches beyond the initial
            mesh's by more than this fraction of the initial diagonal on any side: the
            surface is growing into the background. Allowed: >= 0 (0 = off).
        optimize_positions: False freezes the geometry (colour-only phase).
        optimize_colors: False freezes the colours.
        density_every: recompute TELC density every n remesh calls (0 = only carry it).
            Allowed: >= 0 (0 = off).
        visibility_every: redo the per-vertex view counts (which vertices no training view
            sees, for ``optim.extend_unseen``) every n remesh calls; in between they are
            carried through the remesher like any column (0 = only carry them). Each
            redo renders every training view; 5 (with density_every's schedule) against 1,
            24 views 256², 300 steps, one run each: band Chamfer 0.00066 -> 0.00068, bumpy
            0.00049 -> 0.00051, cup 0.00880 -> 0.00855, with the visibility share of the
            run 12 % -> 2 %. Allowed: >= 0 (0 = off).
        checkpoint_every: steps between checkpoints (0 = only at the end / on Ctrl-C).
            Allowed: >= 0 (0 = off).
        seed: seed of the per-step choice of training views (remeshing draws from
            ``remesh.seed``; render noise from the step number). Allowed: >= 0.
        background: what the renders are composited onto before they are compared with
            the photos (see :mod:`mitremesh.io.background`): "auto" (detected from the
            photos outside the masks: a constant colour, or "photo" where it is not
            constant), "photo" (the photo itself outside the masks), "black", "white" or
            "R,G,B". It replaces render.background during refinement.
        deterministic: run Dr.Jit single-threaded so that a run, and a run resumed from a
            checkpoint, repeat bit for bit (multi-threaded atomic gradient sums vary in
            their last bits). Costs speed on machines with many cores.
        coarse_until: share of the steps (the first ones) rendered and compared at the
            coarse level: photos, masks, cameras and pseudo-GT maps divided in size by
            ``coarse_downscale``. Its loss is smoother (fine texture seen at grazing
            angles aliases less) and its steps cost about a quarter of the pixels; the
            rest of the run is at full size. 0 disables it; it is skipped (logged) when
            the coarse images would be under 32 px. Allowed: in [0, 1].
        coarse_downscale: the coarse level's image size divisor. Allowed: >= 1.
        coarse_min_error_px: the coarse phase runs only when the initial mesh's silhouette
            error (median over the masked training views, in pixels of the full images;
            ``stats.json["pseudo_gt"]``) is at least this (3 = 1.5 pixels of the default
            coarse level); without masks it is skipped; 0 runs it always. 24 views, 300
            steps, one run each: at 256² (coarse starts, error 3.2-5.1 px) cup 0.0087 ->
            0.0083-0.0087, its grazing-seen bottom 0.021 -> 0.014; forced on at 128² (2.0,
            2.2, 1.2 px) band 0.00132 -> 0.00134, bumpy 0.00097 -> 0.00102, cup 0.00651 ->
            0.00670, and the good start cup (0.27 px) -7.6 % -> +8.3 %. Allowed: >= 0.
    """

    iterations: int = 300
    views_per_step: int = 4
    remesh_every: int = 10
    remesh_in_decay: bool = False
    edge_limits: tuple[float, float] = (0.004, 0.04)
    init_edge: float = 0.0
    min_edge_pixels: float = 2.0
    telc_min_pixels: float = 1.0
    vertex_budget: float = 1.0
    runaway_vertices: float = 3.0
    runaway_bbox: float = 0.1
    optimize_positions: bool = True
    optimize_colors: bool = True
    density_every: int = 5
    visibility_every: int = 5
    checkpoint_every: int = 100
    seed: int = 0
    background: str = "auto"
    deterministic: bool = False
    coarse_until: float = 0.5
    coarse_downscale: float = 2.0
    coarse_min_error_px: float = 3.0
    render: RenderConfig = dataclasses.field(default_factory=RenderConfig)
    #: key -> (old default, where the setting went): older config files load while the
    #: key holds its old default; any other value is an error that says where it went.
    RETIRED: ClassVar[dict[str, tuple]] = {
        "downscale": (1.0, "image downscale is an input setting: pass --downscale N"),
    }
    remesh: RemeshConfig = dataclasses.field(default_factory=RemeshConfig)
    loss: LossConfig = dataclasses.field(default_factory=LossConfig)
    optim: OptimConfig = dataclasses.field(default_factory=OptimConfig)

    RANGES: ClassVar[dict[str, str]] = {
        "iterations": ">= 1",
        "views_per_step": ">= 1",
        "remesh_every": ">= 0 (0 = off)",
        "edge_limits": "> 0",
        "init_edge": ">= 0",
        "min_edge_pixels": ">= 0",
        "telc_min_pixels": ">= 0",
        "vertex_budget": ">= 0",
        "runaway_vertices": ">= 0 (0 = off)",
        "runaway_bbox": ">= 0 (0 = off)",
        "density_every": ">= 0 (0 = off)",
        "visibility_every": ">= 0 (0 = off)",
        "checkpoint_every": ">= 0 (0 = off)",
        "seed": ">= 0",
        "coarse_until": "in [0, 1]",
        "coarse_downscale": ">= 1",
        "coarse_min_error_px": ">= 0",
    }

    def __post_init__(self) -> None:
        check_ranges(self)


def preset(name: str) -> RefineConfig:
    """Named presets.

    - ``synthetic``: generated scenes and NeRF-synthetic captures on a CPU budget.
    - ``dtu``/``dtc``: the paper's settings, 1000 iterations, ε 0.5, edge limits at the
      knee of its Table 6, (4e-4, 4e-3) in normalized units (object inside the unit
      sphere, i.e. a bounding-box diagonal of about 2, so the fractions below are half
      the paper's numbers). On DTU scan 65 at full resolution the paper measured 159k
      vertices and Chamfer 0.76 there, 609k and the same 0.76 at (2e-4, 2e-3), 46k and
      0.82 at (8e-4, 8e-3); its main DTU setting (1e-4, 1e-3) lies past the knee. On
      photos too coarse for these limits (the pixel floor above their maximum, e.g. DTU
      at ``--downscale`` 2 or 4) the limits move up to the pixel floor, keeping their
      ratio (:func:`mitremesh.optimize.limits.active_edge_limits`, with the measurement
      that decided it); ``min_edge_pixels = 0`` keeps them, under ``vertex_budget``.
    - ``fast``: a short smoke-test run.
    """
    if name == "synthetic":
        return RefineConfig()
    if name == "dtu":
        return RefineConfig(iterations=1000, edge_limits=(2e-4, 2e-3))
    if name == "dtc":
        return RefineConfig(iterations=1000, edge_limits=(2e-4, 2e-3))
    if name == "fast":
        return RefineConfig(iterations=40, remesh_every=10, checkpoint_every=0)
    raise ConfigError(f"unknown preset {name!r}; known: synthetic, dtu, dtc, fast")


PRESETS = ("synthetic", "dtu", "dtc", "fast")


@dataclasses.dataclass
class LargeStepsConfig:
    """Mitsuba's own fixed-topology recipe (``mitremesh refine --method largesteps``).

    Its shape-optimization tutorial: ``direct_projective``, vertex positions parametrized
    by ``mi.ad.LargeSteps`` (u = (I + λL) v, L the combinatorial Laplacian, so λ does not
    depend on the scene scale), a uniform Adam on u, an L1 (or L2) image loss. The
    integrator runs with its own counts (``mi.render(spp=0)``): sppc = ``spp``,
    sppp = ``spp_silhouette``, sppi = 0.

    Attributes:
        iterations: optimization steps (the loop also stops once ``seconds`` is spent).
            Allowed: >= 1.
        seconds: wall-clock budget including set-up; 0 = no budget. Allowed: >= 0.
        views_per_step: views rendered per step; their gradients are summed on a detached
            copy of the positions and pushed through the LargeSteps solve once. Allowed: >= 1.
        lambda_: LargeSteps smoothing weight λ. Allowed: > 0.
        lr: Adam learning rate of the latent positions, times the bounding-box diagonal.
            Allowed: > 0.
        color_lr: Adam learning rate of the vertex colours (clamped to [0, 1] after each
            step). On the 48² band scene (32 s, one view per step) 0.001 / 0.002 / 0.005 /
            0.01 / 0.02 gave held-out masked PSNR 25.1 / 25.6 / 26.0 / 24.6 / 23.4 dB.
            Allowed: > 0.
        spp: direct_projective's sppc (primal and continuous-derivative samples). Allowed: >= 1.
        spp_silhouette: its sppp (primary-visibility silhouette samples per pixel).
            Allowed: >= 0.
        loss: image loss over all pixels, ``"l1"`` (the tutorial's) or ``"l2"``.
        seed: seed of view sampling and of the render seeds. Allowed: >= 0.
    """

    iterations: int = 300
    seconds: float = 0.0
    views_per_step: int = 1
    lambda_: float = 25.0
    lr: float = 0.005
    color_lr: float = 0.005
    spp: int = 2
    spp_silhouette: int = 1
    loss: Literal["l1", "l2"] = "l1"
    seed: int = 0

    RANGES: ClassVar[dict[str, str]] = {
        "iterations": ">= 1",
        "seconds": ">= 0",
        "views_per_step": ">= 1",
        "lambda_": "> 0",
        "lr": "> 0",
        "color_lr": "> 0",
        "spp": ">= 1",
        "spp_silhouette": ">= 0",
        "seed": ">= 0",
    }

    def __post_init__(self) -> None:
        check_ranges(self)


@dataclasses.dataclass
class InitConfig:
    """Initial meshes from depth maps, Gaussian splats or masks (TSDF / visual hull).

    Attributes:
        voxel_size: voxel edge as a fraction of the longest side of the grid bounds
            (1/128 gives 128 voxels along that side). Allowed: in (0, 0.5].
        truncation: TSDF truncation distance in voxels. Allowed: > 0.
        bounds: (x0, y0, z0, x1, y1, z1) world-space grid box; None = estimated from the
            input (depth points, Gaussian centres, or a coarse visual hull of the masks).
        padding: margin added on every side of estimated bounds, as a fraction of their
            extent. Allowed: >= 0.
        chunk_voxels: voxels processed at once; bounds the temporary memory of fusion and
            carving (about 60 bytes per voxel per chunk). Allowed: >= 1.
        min_component_fraction: connected pieces with fewer faces than this fraction of the
            largest piece are removed. Allowed: in [0, 1].
        keep_largest: keep only the largest connected piece.
        carve_missing_depth: where no mask exists, treat pixels without depth (0, inf,
            NaN) as empty space seen through (generated and Gaussian depth); False treats
            them as unknown (sensor holes).
        depth_is_ray_distance: depth maps hold distance along the pixel ray instead of
            camera-space z; they are converted before fusion.
        depth_scale: scene units per stored depth value, > 0 (``--depth-scale``; 0.001 reads
            16-bit millimetres into a scene in metres). None: depth files hold scene
            units, and integer files are refused (their unit is not guessed). Allowed: > 0.
        hull_min_views: fraction of the views in whose image a voxel must lie to count as
            inside the visual hull (stops stray regions seen by only a few cameras). Allowed: in [0, 1].
        color: per-vertex colours: "photos" (projected into the photos with visibility),
            "volume" (fused colour volume of the TSDF), or "none".
        gaussian_spp: samples per pixel when rendering Gaussian splats to depth. Allowed: >= 1.
        gaussian_alpha: rendered Gaussian opacity below which a pixel counts as empty. Allowed: in [0, 1].
        gaussian_depth: which rendered Gaussian depth is fused: "median" (where the
            transmittance reaches 0.5; sharp at depth edges) or "expected" (opacity-weighted
            mean z).
    """

    voxel_size: float = 1.0 / 128.0
    truncation: float = 4.0
    bounds: tuple[float, float, float, float, float, float] | None = None
    padding: float = 0.05
    chunk_voxels: int = 1 << 17
    min_component_fraction: float = 0.05
    keep_largest: bool = False
    carve_missing_depth: bool = True
    depth_is_ray_distance: bool = False
    depth_scale: float | None = None
    hull_min_views: float = 0.5
    color: Literal["photos", "volume", "none"] = "photos"
    gaussian_spp: int = 4
    gaussian_alpha: float = 0.5
    gaussian_depth: Literal["median", "expected"] = "median"

    RANGES: ClassVar[dict[str, str]] = {
        "voxel_size": "in (0, 0.5]",
        "truncation": "> 0",
        "padding": ">= 0",
        "chunk_voxels": ">= 1",
        "min_component_fraction": "in [0, 1]",
        "depth_scale": "> 0",
        "hull_min_views": "in [0, 1]",
        "gaussian_spp": ">= 1",
        "gaussian_alpha": "in [0, 1]",
    }

    def __post_init__(self) -> None:
        check_ranges(self)


@dataclasses.dataclass
class RelightConfig:
    """Material transfer, fine-tuning/estimation and env-map relighting (DESIGN §10).

    Attributes:
        iterations: material fine-tuning iterations after a transfer (0 = none). Allowed: >= 0.
        estimate_iterations: iterations when materials are estimated without a cloud. Allowed: >= 0.
        lr: Adam learning rate of the material values (they live in [0, 1]). Allowed: > 0.
        lr_final: learning rate reached at the last iteration (exponential decay). Allowed: > 0.
        views_per_iter: photos rendered per iteration. Allowed: >= 1.
        spp_train: samples per pixel of the differentiable (``prb``) renders. Allowed: >= 1.
        spp_render: samples per pixel of the relit (``path``) renders. Allowed: >= 1.
        max_depth: path length of both integrators (the photos' renderer should match). Allowed: >= 1.
        loss: "l2" or "l1" image loss inside the masks.
        smooth_weight: weight of the uniform-Laplacian smoothness term on the materials
            (filters transfer noise; relative to the image loss, both as means). Allowed: >= 0.
        fit_metallic: optimize metallic too (R3DG has none; off keeps it as transferred).
        min_roughness: lower clamp of roughness while fitting. Allowed: in [0, 1].
        average_from: the fit returns the mean of the iterates from this fraction of the
            run on (Polyak averaging against Monte-Carlo gradient noise; 1.0 = last iterate). Allowed: in [0, 1].
        albedo_solver: "jacobi" (default): base colour takes preconditioned Gauss-Newton
            steps (diagonal scale from one backward pass per photo; the image is nearly
            linear in albedo), roughness/metallic use Adam; "adam": Adam for all.
        jacobi_step: step fraction of the Jacobi albedo update (<= 1). Allowed: in (0, 1].
        roughness_lr_scale: Adam learning rate of roughness/metallic relative to ``lr``. Allowed: > 0.
        transfer: "auto" (one-to-one when the cloud is our binding or keeps its count and
            order, else k-NN), "index" (one-to-one by index) or "knn"; see
            :mod:`mitremesh.relight.transfer`.
        knn: neighbours of the k-NN transfer. Allowed: >= 1.
        normal_cos: minimum normal agreement (cosine) of the k-NN transfer. Allowed: in [-1, 1].
        envmap_convention: "r3dg" (z-up lat-long lookup of R3DG) or "mitsuba" (y-up).
        envmap_rotation: rotation of the env maps about the world up axis, degrees. Allowed: in [-360, 360].
        photo_srgb: photos are sRGB-encoded (converted to linear before fitting, so the
            materials are linear albedo). ``mitremesh relight`` sets it from the capture's
            ``color_space`` unless ``--srgb``/``--linear`` or a config file says otherwise.
        estimate_init: initial materials of an estimation: "shading" fits albedo and
            roughness per vertex over the views against path-traced shading under the
            training light (shadowing and interreflection included;
            :mod:`mitremesh.relight.shading`); "scale" takes the vertex/photo colours with
            one global brightness factor and roughness 0.5.
        seed: view-sampling and render seed. Allowed: >= 0.
    """

    iterations: int = 100
    estimate_iterations: int = 300
    estimate_init: Literal["shading", "scale"] = "shading"
    lr: float = 0.03
    lr_final: float = 0.005
    views_per_iter: int = 2
    spp_train: int = 8
    spp_render: int = 64
    max_depth: int = 4
    loss: Literal["l2", "l1"] = "l2"
    smooth_weight: float = 0.05
    fit_metallic: bool = False
    min_roughness: float = 0.05
    average_from: float = 0.5
    albedo_solver: Literal["jacobi", "adam"] = "jacobi"
    jacobi_step: float = 1.0
    roughness_lr_scale: float = 0.3
    transfer: Literal["auto", "index", "knn"] = "auto"
    knn: int = 8
    normal_cos: float = 0.5
    envmap_convention: Literal["r3dg", "mitsuba"] = "r3dg"
    envmap_rotation: float = 0.0
    photo_srgb: bool = False
    seed: int = 0

    RANGES: ClassVar[dict[str, str]] = {
        "iterations": ">= 0",
        "estimate_iterations": ">= 0",
        "lr": "> 0",
        "lr_final": "> 0",
        "views_per_iter": ">= 1",
        "spp_train": ">= 1",
        "spp_render": ">= 1",
        "max_depth": ">= 1",
        "smooth_weight": ">= 0",
        "min_roughness": "in [0, 1]",
        "average_from": "in [0, 1]",
        "jacobi_step": "in (0, 1]",
        "roughness_lr_scale": "> 0",
        "knn": ">= 1",
        "normal_cos": "in [-1, 1]",
        "envmap_rotation": "in [-360, 360]",
        "seed": ">= 0",
    }

    def __post_init__(self) -> None:
        check_ranges(self)


@dataclasses.dataclass
class SceneConfig:
    """Generated test scenes (``mitremesh make-scene``, ``scenegen.make_scene``).

    Attributes:
        views: number of cameras (on rings at -20°, 15° and 45° elevation).
        resolution: image width = height in pixels.
        seed: seeds camera jitter and the initial mesh's error field.
        gt_faces: face budget of the GT mesh (None = the object's default, 40k-60k).
        spp: samples per pixel of the unlit reference renderer (rounded up to n×n).
        lit_spp: samples per pixel of the path tracer (lit scene; multi-jittered, rounded
            up to n×n).
        max_depth: path length of the path tracer.
        fov_deg: horizontal field of view.
        held_out_every: every k-th view is held out for testing (3DGS convention: 8).
        envmap: lit scene light: an EXR path, or None for ../shared/data/envmaps/envmap3.exr
            when present and a generated sky otherwise.
        background: what is behind the object in the photos: an RGB triple, "black",
            "white" or "noise" (a smooth random colour texture, new in every view). Black
            gives straight-alpha RGBA photos; anything else RGB photos plus ``masks/``.
    """

    views: int = 24
    resolution: int = 256
    seed: int = 0
    gt_faces: int | None = None
    spp: int = 16
    lit_spp: int = 36
    max_depth: int = 4
    fov_deg: float = 40.0
    held_out_every: int = 8
    envmap: str | None = None
    background: tuple[float, float, float] | str = (0.0, 0.0, 0.0)


@dataclasses.dataclass
class DTUConfig:
    """The DTU evaluation protocol (``mitremesh.evaluate.dtu``); lengths in millimetres.

    Attributes:
        downsample: point density of the reconstruction: the mesh is sampled densely and
            thinned so that no two kept points are closer than this (0.2 mm).
        max_dist: distances of this size or more are left out of both means (20 mm).
        patch: margin around the ObsMask bounding box inside which reconstruction points
            count for completeness (the official script's 60 mm; its upper bound uses
            twice the margin, as that script does).
        mask_dilation: radius in pixels of the disk that dilates each view's mask before
            culling, at an image width of ``dilation_width`` (scaled to the actual width).
        dilation_width: image width at which ``mask_dilation`` holds (DTU: 1600).
        oversample: surface samples per ``downsample**2`` of area before thinning.
        seed: seed of surface sampling and of the thinning order.
    """

    downsample: float = 0.2
    max_dist: float = 20.0
    patch: float = 60.0
    mask_dilation: float = 24.0
    dilation_width: int = 1600
    oversample: float = 2.0
    seed: int = 0


@dataclasses.dataclass
class ChamferConfig:
    """Chamfer distance with a physical scale and a reporting unit (DTC style).

    Attributes:
        samples: area-weighted surface samples per mesh.
        scale: metres per scene unit (used when ``unit`` is a metric unit).
        unit: unit of the reported distances: ``scene`` (raw coordinates), ``m``, ``cm``,
            ``mm``, ``um``, or ``diag`` (fraction of the GT bounding-box diagonal).
        cap: distance cap in the reported unit (None = no cap).
        cap_mode: ``clip`` (distances above the cap count as the cap) or ``drop``.
        threshold: F-score threshold in the reported unit (None = 1% of the GT diagonal).
        squared: average squared distances instead of distances.
        reduction: ``mean`` (average of the two directions) or ``sum``.
        seed: sampling seed.
    """

    samples: int = 100_000
    scale: float = 1.0
    unit: Literal["scene", "m", "cm", "mm", "um", "diag"] = "scene"
    cap: float | None = None
    cap_mode: Literal["clip", "drop"] = "clip"
    threshold: float | None = None
    squared: bool = False
    reduction: Literal["mean", "sum"] = "mean"
    seed: int = 0


@dataclasses.dataclass
class EvalConfig:
    """``mitremesh eval``: held-out rendering metrics, geometry metrics and the report.

    Attributes:
        spp: samples per pixel of the evaluation renders.
        test_every: every n-th view is a test view; 0 = the capture's own split (its
            ``held_out`` list, else every 8th view, as 3DGS does).
        report_views: held-out views shown in the HTML report.
        error_max: mean absolute RGB error mapped to the top of the heat-map colour scale.
        background: what renders are composited onto (``RefineConfig.background``);
            with "auto" a refine stats.json's own background is used when one is given.
        chamfer: Chamfer settings (geometry against a GT mesh).
        dtu: DTU protocol settings (geometry against the official STL points).
    """

    spp: int = 4
    test_every: int = 0
    report_views: int = 4
    error_max: float = 0.25
    background: str = "auto"
    chamfer: ChamferConfig = dataclasses.field(default_factory=ChamferConfig)
    dtu: DTUConfig = dataclasses.field(default_factory=DTUConfig)
