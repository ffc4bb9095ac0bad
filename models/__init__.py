"""Shipped robot files (MJCF): installed as package data of ``stereo_servo.models`` (see ``stereo_servo.data``)."""
