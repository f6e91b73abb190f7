"""Shared helpers of the tests (no tests here): hand-made scenes, model builders, data copies and runs."""
