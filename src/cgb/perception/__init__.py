"""Perception: typed VLM questions, the query parser, chat-model / HF / oracle backends, stitching."""

from __future__ import annotations

from cgb.perception.base import Detector, Perception, Segmenter
from cgb.perception.detections import Detections2D, box_iou_2d
from cgb.perception.query import ParsedQuery, parse_query, same_category
from cgb.perception.questions import Answer, Question, VisionLanguageModel, ask_with_feedback

__all__ = [
    "Answer",
    "Detections2D",
    "Detector",
    "ParsedQuery",
    "Perception",
    "Question",
    "Segmenter",
    "VisionLanguageModel",
    "ask_with_feedback",
    "box_iou_2d",
    "parse_query",
    "same_category",
]
