"""Variant selection and idempotent per-variant registration of our Mitsuba plugins."""

from __future__ import annotations

import importlib
import logging
import os
import sys
import weakref
from collections.abc import Callable

from .llvm import BackendError, configure_libllvm

log = logging.getLogger(__name__)

DEFAULT_VARIANT = "llvm_ad_rgb"
ALIASES = {"llvm": "llvm_ad_rgb", "cuda": "cuda_ad_rgb", "cpu": "llvm_ad_rgb", "gpu": "cuda_ad_rgb"}

#: Modules that declare plugins with @plugin; ensure() imports them (by name, so this
#: layer does not depend on the layers above it) before registering.
PLUGIN_MODULES = ("mitremesh.render.integrator", "mitremesh.render.gaussians")

# kind -> name -> factory(props) ; filled by the render layer through @plugin.
_PLUGINS: dict[tuple[str, str], Callable] = {}
_REGISTERED: set[tuple[str, str, str]] = set()
# Objects holding Mitsuba scenes/sensors of the active variant (see track()).
_LIVE: weakref.WeakSet = weakref.WeakSet()


def plugin(kind: str, name: str) -> Callable[[Callable], Callable]:
    """Class decorator: register ``cls`` as Mitsuba plugin ``name`` of ``kind`` on ensure().

    ``kind`` is "integrator", "bsdf", "emitter", "sensor", ... (``mi.register_<kind>``).
    The class is created lazily per variant by the decorated factory, so defining it does
    not import mitsuba.
    """

    def deco(factory: Callable) -> Callable:
        _PLUGINS[(kind, name)] = factory
        return factory

    return deco


def resolve_variant(variant: str | None) -> str:
    """``variant`` with aliases expanded; None = the active variant, else
    ``$MITREMESH_VARIANT``, else llvm_ad_rgb."""
    v = variant or active_variant() or os.environ.get("MITREMESH_VARIANT") or DEFAULT_VARIANT
    return ALIASES.get(v, v)


def active_variant() -> str | None:
    """The variant Mitsuba currently uses, or None when mitsuba is not imported/set."""
    if "mitsuba" not in sys.modules:
        return None
    import mitsuba as mi

    return mi.variant()


def track(obj: object) -> None:
    """Note that ``obj`` holds Mitsuba objects of the active variant (until it is freed):
    :func:`ensure` then refuses to switch variant, which would invalidate them."""
    _LIVE.add(obj)


def _check_switch(current: str | None, variant: str) -> None:
    if current is None or current == variant:
        return
    live = list(_LIVE)
    if live:
        names = sorted({type(o).__name__ for o in live})
        raise BackendError(
            f"cannot switch the Mitsuba variant from {current!r} to {variant!r}: {len(live)} "
            f"object(s) built under {current!r} are alive ({', '.join(names)}); free them "
            "first, or choose the variant before building anything"
        )


def ensure(variant: str | None = None):
    """Make Mitsuba usable with ``variant`` and register our plugins.

    ``variant`` None keeps the active variant (a process that chose ``cuda_ad_rgb`` stays
    on it); with none active it is ``$MITREMESH_VARIANT`` or llvm_ad_rgb. Safe to call many
    times: the variant is set only when it changes and each plugin is registered once per
    variant. Returns the ``mitsuba`` module.

    Raises:
        BackendError: the variant is unknown or cannot run here (no libLLVM >= 16, no GPU),
            or switching it would invalidate live objects (see :func:`track`).
    """
    variant = resolve_variant(variant)
    if variant.startswith("llvm") and "drjit" not in sys.modules:
        configure_libllvm()  # before drjit initializes its LLVM backend
    import drjit as dr
    import mitsuba as mi

    if variant not in mi.variants():
        raise BackendError(f"unknown Mitsuba variant {variant!r}; available: {mi.variants()}")
    backend = dr.JitBackend.CUDA if variant.startswith("cuda") else dr.JitBackend.LLVM
    if variant.split("_")[0] in ("llvm", "cuda") and not dr.has_backend(backend):
        what = "a CUDA GPU and driver" if backend == dr.JitBackend.CUDA else "libLLVM >= 16"
        raise BackendError(f"variant {variant!r} is not available on this machine (needs {what})")
    if mi.variant() != variant:
        _check_switch(mi.variant(), variant)
        mi.set_variant(variant)
        log.debug("mitsuba variant set to %s", variant)
    _register_plugins(mi, variant)
    return mi


def _register_plugins(mi, variant: str) -> None:
    for name in PLUGIN_MODULES:
        if name not in sys.modules:
            importlib.import_module(name)
    for (kind, name), factory in _PLUGINS.items():
        key = (variant, kind, name)
        if key in _REGISTERED:
            continue
        register = getattr(mi, f"register_{kind}")
        cls = factory()
        register(name, lambda props, _cls=cls: _cls(props))
        _REGISTERED.add(key)


class single_threaded:
    """Context manager: run Dr.Jit kernels on one thread (bit-for-bit reproducible).

    Gradients are accumulated with atomic float additions; with several threads their
    order, and so the last bits of the sums, vary from run to run. One thread fixes it.
    """

    def __init__(self, enabled: bool = True):
        self.enabled = enabled
        self._saved = None

    def __enter__(self):
        if self.enabled:
            import drjit as dr

            self._saved = dr.thread_count()
            dr.set_thread_count(1)
        return self

    def __exit__(self, *exc):
        if self._saved is not None:
            import drjit as dr

            dr.set_thread_count(self._saved)
        return False
