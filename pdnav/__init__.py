"""The pdnav app: the ``pdnav`` command line and the local launcher on top of services and pdnav_core.

Layers point one way: ``pdnav_core`` (algorithms, data I/O, stream logic) <- ``services`` (one process per
pipeline stage on Zenoh) <- ``pdnav`` (this package: argument parsing, launching, benchmarks of the whole
pipeline). See docs/ARCHITECTURE.md.
"""
