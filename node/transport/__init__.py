"""Transports: how a node's runtime talks to the swarm.

``base`` defines the small interface; ``zenoh_adapter`` implements it over Eclipse Zenoh (the
only module of the project that imports zenoh); ``memory`` implements it as an in-process bus
on a simulated clock for fast, seeded, bit-reproducible experiments.
"""
