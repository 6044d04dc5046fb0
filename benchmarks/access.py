"""Two routers for measuring what the stack's access control costs (``rtamp bench bus``'s ``access``
group): one enforcing it, one admitting everyone, with the benchmark's driver joined to each.

The enforcing router carries the shipped graph's whole rule set with the benchmark's identities added,
so each sample is judged against as many rules as on a stack.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import ExitStack, contextmanager
from pathlib import Path

from benchmarks.peer import FLOOD, FLOOD_ROUTER, PING, PONG, peer_name
from cli.access import Grant, grants, write
from cli.graph import load
from cli.supervise import StackDir
from common.bus import Bus, BusConfig
from common.procs import PYTHON, Proc, private_router
from common.topics import alive_key

__all__ = ["Side", "sides"]

DRIVER = "bench"


def _bench_grants() -> list[Grant]:
    """The benchmark's driver and its typed peers, each granted exactly its keys."""
    ping, pong, flood = (t.key("sim") for t in (PING[True], PONG[True], FLOOD))
    echo, count = peer_name("echo", True), peer_name("count", True)
    return [
        Grant(identity=DRIVER, about="the benchmark's driver", puts=(ping, flood), subscribes=(pong,)),
        Grant(
            identity=echo, about="echo peer", puts=(pong,), subscribes=(ping,), token=alive_key("sim", echo)
        ),
        Grant(identity=count, about="counting peer", subscribes=(flood,), token=alive_key("sim", count)),
    ]


class Side:
    """One router and the driver's session on it; ``credentials`` when the router enforces access."""

    def __init__(self, router: str, credentials: Path | None) -> None:
        self.router = router
        self.credentials = credentials
        self.bus = Bus(BusConfig(router=router, credential=self.credential(DRIVER)), "sim", DRIVER)

    def credential(self, identity: str) -> str:
        return str(self.credentials / identity) if self.credentials else ""

    def peer(self, log_dir: Path, mode: str, *extra: str) -> Proc:
        """A typed peer (``echo`` or ``count``) on this side's router, with its credential."""
        args = [PYTHON, "-m", "benchmarks.peer", mode, "--typed", "--router", self.router, *extra]
        args += ["--credential", self.credential(peer_name(mode, True))]
        return Proc(args, log_dir / f"{peer_name(mode, True)}.log")


@contextmanager
def sides(work: Path) -> Iterator[dict[str, Side]]:
    """``{"open": ..., "acl": ...}``: a side's peers log into ``work/<side>``."""
    acl = StackDir(work / "acl")
    acl.root.mkdir(parents=True)
    write(acl, [*grants(load(), "sim"), *_bench_grants()], "sim")
    (work / "open").mkdir()
    with ExitStack() as stack:
        open_router = stack.enter_context(private_router(work / "open", settings=FLOOD_ROUTER))
        acl_router = stack.enter_context(
            private_router(work / "acl", access=acl.access, settings=FLOOD_ROUTER)
        )
        sides = {"open": Side(open_router, None), "acl": Side(acl_router, acl.credentials)}
        for side in sides.values():
            stack.callback(side.bus.close)
        yield sides
