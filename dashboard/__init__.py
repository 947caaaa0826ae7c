"""The FastAPI dashboard: a read model of the swarm's messages, a REST API and one HTML page.

``dashboard.read_model.ReadModel`` is fed with the swarm's publications (live over Zenoh by
``dashboard.service``, or from an MCAP recording); ``dashboard.app.create_app`` serves it. The
dashboard only reads: it never mutates a ledger.
"""
