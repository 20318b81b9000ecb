"""The train and evaluate stages: the RBF network, its optimisers, baselines, metrics, models."""

from __future__ import annotations

from .baselines import BaseRateModel, GaussianModel, HistogramModel, PriorModel
from .evaluation import evaluate_model
from .metrics import Score, ScoreAccumulator, score
from .modelfile import Predictor, TrainedModel, load_model, save_model
from .network import RBFNetwork
from .rangestats import InputAxis, RangeStats
from .training import train_model

__all__ = [
    "BaseRateModel",
    "GaussianModel",
    "HistogramModel",
    "InputAxis",
    "Predictor",
    "PriorModel",
    "RBFNetwork",
    "RangeStats",
    "Score",
    "ScoreAccumulator",
    "TrainedModel",
    "evaluate_model",
    "load_model",
    "save_model",
    "score",
    "train_model",
]
