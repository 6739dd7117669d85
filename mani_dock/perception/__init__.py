"""Perception: detecting the charging pattern in head-camera images, and the data to train it."""
