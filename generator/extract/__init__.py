"""Drone extraction: frames -> registration -> detections -> oriented boxes -> tracks."""
