"""gcmlite: graph convolutional memory (Morad et al., ICLR 2022) in plain PyTorch.

The core (graph, layers, priors, learned, gcm) and the baselines depend on torch and numpy
only; envs, ppo and experiments need gymnasium (and tqdm), plots needs matplotlib.
"""
from .baselines import DNC, GRU, GTrXL, LSTM, MLP, count_parameters
from .gcm import GCM
from .graph import Edges, GraphState, Shifts, Vertices
from .layers import GraphConv
from .learned import LearnedPrior
from .priors import (DensePrior, EmptyPrior, IdentityPrior, LatentPrior, Prior, SpatialPrior,
                     TemporalPrior, UnionPrior, VertexPrior)

__all__ = [
    "GCM", "GraphState", "Vertices", "Edges", "Shifts", "GraphConv", "Prior", "EmptyPrior", "DensePrior",
    "TemporalPrior", "SpatialPrior", "LatentPrior", "IdentityPrior", "VertexPrior", "UnionPrior",
    "LearnedPrior", "MLP", "LSTM", "GRU", "GTrXL", "DNC", "count_parameters",
]
__version__ = "0.1.0"
