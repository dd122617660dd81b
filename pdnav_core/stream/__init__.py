"""Stream logic: what the services do to message streams, as pure code (no Zenoh, no threads of its own).

Between the algorithms (the rest of ``pdnav_core``) and the processes (``services/``): loss accounting by
sequence number (:mod:`.gaps`), splitting a stream among K workers (:mod:`.share`), each camera's frame order
(:mod:`.reorder`) and the tracker behind it (:mod:`.tracking`), the planner's state between messages
(:mod:`.planning`), holding the newest messages by key (:mod:`.hold`), the viewer's display state
(:mod:`.display`) and the annotated video frames (:mod:`.annotate`). A service subscribes, calls these and
publishes; everything here is tested without a Zenoh session.
"""
