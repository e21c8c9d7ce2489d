"""Evolution strategies behind an ask/tell interface; numpy only, no knowledge of robots."""

from evofeat.es.openai_es import OpenAIES, centered_ranks

__all__ = ["OpenAIES", "centered_ranks"]
