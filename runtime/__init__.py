"""The Zenoh side shared by every process: session configuration and opening, stop
signals, thread limits and logging. The services (worker, aggregator, client) and the
router are thin shells over the pure parts, built on these helpers."""
