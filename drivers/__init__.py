"""CAN bus factory, CiA 301/402 protocol (drive and master side) and virtual servo drives."""

from drivers import compiled as _compiled

# The hot-path modules load compiled when a build of these sources exists (drivers.compiled).
_compiled.install()
