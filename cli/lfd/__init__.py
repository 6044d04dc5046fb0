"""``rtamp lfd``: learning a task from demonstrations and running it (the second seed's DMP plan)."""

from cli.lfd.command import register

__all__ = ["register"]
