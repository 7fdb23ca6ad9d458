"""Reading the harness's config in a backend, whether it is an omegaconf DictConfig, a dict
or a plain object (tests build all three)."""

from __future__ import annotations


def cfg_get(cfg, key: str, default=None):
    """``cfg[key]`` (or ``cfg.key``), with ``default`` where it is missing or ``None``
    (a ``null`` in a backend's yaml means "use the preset's value")."""
    try:
        value = cfg.get(key, default)
    except AttributeError:
        value = getattr(cfg, key, default)
    return default if value is None else value


def preset_with_overrides(presets: dict[str, dict], algo_cfg, algo: str) -> tuple[str, dict]:
    """``(name, settings)``: the preset ``algo_cfg.preset`` (default ``tiny``) of ``presets`` with
    every non-null key of ``algo_cfg`` replacing the preset's value. The harness's shared keys
    (:data:`dreamsmooth.backends.registry.SHARED_ALGO_KEYS`) are skipped; an unknown preset raises
    ``ValueError`` and an unknown key ``KeyError``, both naming ``algo``'s allowed values."""
    from dreamsmooth.backends.registry import SHARED_ALGO_KEYS

    items = dict(algo_cfg.items()) if algo_cfg is not None else {}
    preset = items.get("preset") or "tiny"
    if preset not in presets:
        raise ValueError(f"unknown {algo} preset {preset!r}; choose from {sorted(presets)}")
    settings = dict(presets[preset])
    for k, v in items.items():
        if k in SHARED_ALGO_KEYS or v is None:
            continue
        if k not in settings:
            raise KeyError(f"unknown {algo} key algo.{k}; the {algo} settings are {sorted(settings)}")
        settings[k] = v
    return preset, settings
