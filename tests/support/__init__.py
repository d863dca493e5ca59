"""Helpers shared by unit and end-to-end tests (never tests themselves): fake wire messages, synthetic
trials, deterministic scoring executors. Unit tests import from here, never from ``tests.e2e``."""
