"""The simulator core: a pure, seeded, steppable library (no networking).

Public API: ``simulator.simulation.Simulation``, ``simulator.scenario.Scenario``,
``load_scenario``, ``default_scenario``; messages are ``node.messages`` types. See
docs/simulator.md.
"""
