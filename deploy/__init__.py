"""Deployment on one machine: process supervision and the :class:`Deployment` API (router,
aggregator and workers, recorded in a state file), with the Zenoh configs beside it
(``local/`` for one machine, ``hosts/`` for several)."""
