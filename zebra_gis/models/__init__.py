"""Shipped ONNX models (``detector.onnx``, ``classifier.onnx``) and their onnxruntime wrapper
(:mod:`zebra_gis.models.runtime`). See ``docs/model_card.md``."""
