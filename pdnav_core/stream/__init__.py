"""Stream logic: what the services do to message streams, as pure code (no Zenoh, no threads of its own).

Between the algorithms (the rest of ``pdnav_core``) and the processes (``services/``): loss accounting by
sequence number (:mod:`.gaps`), splitting a stream among K workers (:mod:`.share`), restoring each camera's
frame order before the tracker (:mod:`.reorder`), holding the newest messages by key (:mod:`.hold`) and the
viewer's display state (:mod:`.display`). A service subscribes, calls these and publishes; everything here is
tested without a Zenoh session.
"""
