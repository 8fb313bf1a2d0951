"""taichi_sph: weakly-compressible SPH in Taichi for turbulent open-channel flow over rough beds."""
try:
    from importlib.metadata import version as _version

    __version__ = _version("taichi_sph")
except Exception:  # pragma: no cover - running from a source tree without installing
    __version__ = "0.1.0+source"
