"""The plug's weld: holds under gravity and small pulls, lets go above a release force drawn per seed;
only a pull out of the socket counts, never a push into it or a shove sideways."""

from __future__ import annotations

import pytest

from services.twin.scenes import build_scene
from services.twin.scenes.plug import RELEASE_FORCE_RANGE_N
from tests.services.twin.scripted import H, facts, steps


def pull(sim, force_n: float) -> None:
    push(sim, [-force_n, 0.0, 0.0])


def push(sim, force_n: list[float]) -> None:
    """A force (N, world axes) on the plug: the socket's face looks to -x, so -x pulls the plug out."""
    sim.data.xfrc_applied[sim.model.body("plug").id, :3] = force_n


def test_release_force_is_drawn_from_the_seed():
    forces = {build_scene("plug", seed, None).plugs[0].release_force_n for seed in range(5)}
    assert len(forces) == 5
    assert all(RELEASE_FORCE_RANGE_N[0] <= f <= RELEASE_FORCE_RANGE_N[1] for f in forces)


@pytest.mark.physics
def test_plug_stays_in_under_gravity_and_a_small_pull(plug_sim):
    sim = plug_sim
    seated = sim.true_pose("plug")[0]
    pull(sim, 10.0)
    steps(sim, 0.5)
    pull(sim, 0.0)
    assert "connected(plug, socket)" in facts(sim)
    assert sim.true_pose("plug")[0] == pytest.approx(seated, abs=5e-4)


@pytest.mark.physics
def test_plug_releases_once_the_pull_exceeds_the_release_force(plug_sim):
    sim = plug_sim
    release = sim.releases["plug"]
    force, ramp_n_per_step = release.force_n, 0.05
    applied = 0.0
    while "connected(plug, socket)" in facts(sim):
        applied += ramp_n_per_step
        pull(sim, applied)
        sim.step()
        assert applied < force + 2.0, "still connected well above the release force"
    pull(sim, 0.0)
    assert applied == pytest.approx(force, abs=1.0)
    assert release.released_ns == pytest.approx(sim.time_ns, abs=sim.dt_ns)
    steps(sim, 0.2)
    assert sim.outcome(H).measures["plug_travel_m"] > 0.01


@pytest.mark.physics
def test_a_push_into_the_socket_or_a_shove_sideways_pulls_no_plug_out(plug_sim):
    sim = plug_sim
    release = sim.releases["plug"]
    twice = 2.0 * release.force_n
    for force in ([twice, 0.0, 0.0], [0.0, twice, 0.0], [0.0, 0.0, twice]):
        push(sim, force)
        steps(sim, 0.2)
        assert release.pull_n(sim.data) < release.force_n / 2, force
        assert "connected(plug, socket)" in facts(sim), f"{force} N let the plug go"
    push(sim, [0.0, 0.0, 0.0])
    assert release.released_ns is None
