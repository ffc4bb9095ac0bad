"""Shipped scene files (TOML): installed as package data of ``stereo_servo.scenes`` (see ``stereo_servo.data``)."""
