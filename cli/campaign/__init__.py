"""The robustness campaign (issue 7): seeded, randomised episodes of the scenarios in every mode,
resumable, and a report of success rates, latencies, reactions, false triggers and CPU time."""

from cli.campaign.command import campaign, register

__all__ = ["campaign", "register"]
