"""Hand-made evaluation results for the sweep tests."""

from __future__ import annotations

METRICS = ("count", "choice_difficulty", "gaussian_choice_difficulty", "hucb")
RULES = ("fraction", "rate", "cost", "risk")


def fake_results(cell, with_rules: bool) -> dict:
    """A results document of the shape `run_evaluation` returns (with `metrics.<m>.rules` if with_rules)."""
    metrics = {}
    for i, name in enumerate(METRICS):
        m = {"tnr": 0.1 * i, "tpr": 0.9, "f1": 0.8, "precision": 0.7, "autonomy": 0.95, "auroc": 0.6 + 0.01 * i}
        if with_rules:
            m["rules"] = {rule: {"tnr": 0.2 + j / 10, "tpr": 0.5, "f1": 0.6, "handovers_per_100": 4.0 + j,
                                 "cost": 12.5, "target": None if rule in ("fraction", "cost") else 5.0,
                                 "achieved": 4.5 if rule == "rate" else None}
                          for j, rule in enumerate(RULES)}
        metrics[name] = m
    return {"metrics": metrics, "policy_accuracy": 0.9, "training_steps": 123, "train_seconds": 1.5,
            "wall_seconds": 2.0, "app_version": "0.1.0"}
