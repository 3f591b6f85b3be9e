"""Diagnoses of the front ends' step errors, and analysis tools of the studies."""
