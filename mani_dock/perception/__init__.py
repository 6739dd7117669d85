"""Perception: detecting the charging pattern in head-camera images, and the data to train it.

Importing it registers its detector backends with the task (``detector="classical"``,
``detector="model"``); each loads its libraries when first built.
"""

from mani_dock.task.detection import PatternDetector, register_detector


def _classical(**kwargs) -> PatternDetector:
    from mani_dock.perception.classical import ClassicalDetector

    return ClassicalDetector(**kwargs)


def _model(**kwargs) -> PatternDetector:
    from mani_dock.perception.model import model_detector

    return model_detector(**kwargs)


register_detector("classical", _classical)
register_detector("model", _model)
