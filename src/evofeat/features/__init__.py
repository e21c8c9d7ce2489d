"""Feature extractors learned by self-supervision (torch), their buffer, and the feature phase of a
run. Workers never import this package: they run the exported numpy weights (evofeat.nets)."""

from evofeat.features.buffer import EpisodeBuffer
from evofeat.features.extractors import EXTRACTORS, Extractor, ExtractorSettings

__all__ = ["EXTRACTORS", "EpisodeBuffer", "Extractor", "ExtractorSettings"]
