"""Where a run ends: its budget of environment steps (run.budget_counts says which steps count)
or an early-stop rule (run.stop_fitness, run.stop_patience). A run ends only after a whole
generation, so it may use more than its budget."""

from __future__ import annotations

from collections.abc import Mapping

from evofeat.config import Config, FeaturesSection, RunSection
from evofeat.messages import count

COUNTERS = ("steps_es", "steps_post", "steps_features")


def counted_steps(run: RunSection, counters: Mapping[str, float]) -> int:
    """The steps the budget counts: all of them, or (the authors' way) the ES samples' alone."""
    if run.budget_counts == "es":
        return int(counters["steps_es"])
    return int(sum(counters[key] for key in COUNTERS))


def stop_rule(run: RunSection, best_fitness: float, best_generation: int, generation: int) -> str | None:
    """Why the run is finished before its budget, or None."""
    if run.stop_fitness is not None and best_fitness >= run.stop_fitness:
        return f"best post-evaluated fitness {best_fitness:.2f} reached run.stop_fitness = {run.stop_fitness:g}"
    if run.stop_patience is not None and generation - best_generation >= run.stop_patience:
        return (
            f"no better post-evaluated fitness in the {run.stop_patience} generations since generation "
            f"{best_generation} ({best_fitness:.2f}; run.stop_patience = {run.stop_patience})"
        )
    return None


def update_cap(features: FeaturesSection) -> str:
    """' (at most N updates)' when pre-training is capped, for the lines that announce it."""
    return f" (at most {features.pretrain_max_updates:,} updates)" if features.pretrain_max_updates else ""


def budget_notes(config: Config) -> list[str]:
    """Lines for a budget that the run will exceed, said before it starts: smaller than the most
    steps one generation can take (ES samples and post-evaluation, every episode running to
    eval.max_steps), or than the random-action dataset can take before evolution begins. A run
    ends only after a whole generation, and plays at least one, so it may use more."""
    c = config.resolved()
    notes = []
    bound = (2 * c.es.sample_size * c.eval.episodes + c.eval.post_episodes) * int(c.eval.max_steps)
    if c.run.steps < bound:
        notes.append(
            f"note: one generation can take up to {bound:,} steps "
            f"({2 * c.es.sample_size} samples × {count(c.eval.episodes, 'episode')} + "
            f"{count(c.eval.post_episodes, 'post-evaluation episode')}, up to {c.eval.max_steps:,} steps each), "
            f"more than the budget of {c.run.steps:,}; the run ends only after a whole generation, so it may use more"
        )
    dataset = c.features.random_episodes * int(c.eval.max_steps)
    if c.condition.uses_extractor and c.run.steps < dataset:
        notes.append(
            f"note: the random-action dataset can take up to {dataset:,} steps "
            f"({count(c.features.random_episodes, 'episode')} of up to {c.eval.max_steps:,} steps), more than the budget "
            f"of {c.run.steps:,}; the run then pre-trains, plays one generation and ends "
            "(lower features.random_episodes or raise the budget)"
        )
    return notes
