"""Scenario files shipped with rise-formation-env (loaded by name with ``load_scenario``)."""
