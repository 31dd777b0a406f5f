"""Settings of the textured-asset pipeline (:class:`AssetConfig`, :class:`FinetuneConfig`).

Plain dataclasses with no heavy or optional imports, so the ``export-asset`` command can
show their defaults in its help without loading the pipeline (or pymeshlab and xatlas).
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class FinetuneConfig:
    """Settings of :func:`mitremesh.asset.finetune.finetune_texture`.

    Attributes:
        steps: optimizer steps (0 = none).
        lr: Adam learning rate (texel values are in [0, 1]); on a generated 128² scene
            (3000 faces, 512² texture, 40-80 steps) 0.01 raised the loss, 0.003 and 0.001
            gained 0.95 and 0.97 dB held-out masked PSNR.
        views_per_step: training views rendered per step.
        spp: samples per pixel of each render.
        ssim_weight: share of (1 - SSIM) in the loss, as ``LossConfig.ssim_weight``.
        rgb_mask_erode: mask erosion (pixels) of the loss, as ``LossConfig.rgb_mask_erode``.
        average_from: fraction of the steps after which the iterates are averaged; the
            result is their mean (1 = the last iterate). With a few samples per texel per
            step the iterates are noisy: on DTU scan 65 (20k faces, 2048², lr 0.002) the
            held-out masked PSNR of single iterates moved by 0.14 dB between steps 100 and
            150, while the training loss kept falling.
        seed: view order and sample seeds.
    """

    steps: int = 0
    lr: float = 0.002
    views_per_step: int = 4
    spp: int = 4
    ssim_weight: float = 0.2
    rgb_mask_erode: int = 1
    average_from: float = 0.5
    seed: int = 0


@dataclass
class AssetConfig:
    """Settings of :func:`mitremesh.asset.export.make_asset`.

    Attributes:
        faces: face budget of the decimated mesh.
        bake: where the texels' colours come from: ``mesh`` (the dense mesh's colours at
            the nearest surface point along the normal) or ``photos`` (the training photos
            projected onto the light mesh, :func:`mitremesh.asset.bake.photo_texel_colors`;
            needs a capture). ``mesh`` is the default because it measured better: on DTU
            scan 65 at ``--downscale`` 4 (dense 160k faces, 23.55 dB held-out masked PSNR),
            20k faces with a 1024² texture gave 23.49 dB from the mesh and 21.56 dB from the
            photos (20.46 dB with cos⁴ view weights): a refined mesh's colours are fitted by
            the same renderer to all photos at once, while projecting each photo onto a
            surface that is slightly off smears its misregistration into the texels.
        texture: texture side in texels.
        padding: gutter between atlas charts in texels.
        background: behind the object in the photos (``RefineConfig.background``).
        spp: samples per pixel of evaluation renders.
        color_space: what the mesh's colours hold, ``srgb`` or ``linear``, when no capture
            is given (with one: the capture's, ``capture.meta["color_space"]``).
        finetune: texture fine-tuning (``finetune.steps`` 0 = off).
    """

    faces: int = 20_000
    bake: str = "mesh"
    texture: int = 2048
    padding: int = 4
    background: str = "auto"
    spp: int = 4
    color_space: str = "srgb"
    finetune: FinetuneConfig = field(default_factory=FinetuneConfig)
