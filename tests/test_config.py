"""Configuration: paper defaults, the reference-code profile, TOML loading with
errors that name the key and the file, and CLI flags over the file."""
from __future__ import annotations

import dataclasses

import pytest

from subcdm.orchestrator.cli import build_parser, config_from_args
from subcdm.core.config import Config, ConfigError, build, from_dict, load, to_dict


def write(tmp_path, text, name="run.toml"):
    path = tmp_path / name
    path.write_text(text)
    return str(path)


def parse(*argv):
    return config_from_args(build_parser().parse_args(["simulate", *argv]))


# --------------------------------------------------------------------------- defaults


def test_defaults_are_the_papers_values():
    c = Config()
    assert c.profile == "paper" and c.robots == 100 and c.tick_rate == 10
    assert (c.arena.size, c.arena.tile) == (8.0, 0.2)
    assert (c.body.diameter, c.body.proximity_range) == (0.17, 0.1)
    assert c.comm.range == 1.0 and c.comm.drop == 0.0 and c.comm.period == 1
    assert c.noise.ground == 0.0
    w = c.controller.walk
    assert (w.max_speed, w.straight_mean_s, w.rotate_max_s) == (0.32, 40.0, 4.5)
    d = c.controller.dmvd
    assert (d.explore_mean_s, d.dissemination_g_s, d.voter_rule) == (10.0, 10.0,
                                                                     "random-neighbour")
    lp = c.controller.leader
    assert (lp.role_mean_s, lp.hop_timeout_s, lp.leader_hop) == (20.0, 5.0, 0)
    assert (lp.n_op, lp.r_op, lp.tau_op_s, lp.k, lp.s_time_limit_s) == (10, 0.8, 10.0, 2, 150.0)
    assert lp.election == "off"          # the paper's baseline: a random, fixed leader
    dp = c.controller.distributed
    assert (dp.role_mean_s, dp.p_step, dp.relay_slots) == (20.0, 0.1, 3)
    # the authors' code's reading of alpha (docs/fidelity.md, "The default reading of
    # alpha": the verdicts chose it)
    assert (dp.gamma, dp.alpha_step, dp.alpha_hold_s) == (0.01, 0.05, 50.0)
    assert dp.alpha_update == "per-tick"
    assert (c.decision.threshold, c.decision.hold_s) == (0.8, 30.0)
    assert load() == Config()


def test_reference_code_profile_changes_the_documented_values(tmp_path):
    for cfg in (build({"profile": "reference-code"}),
                load(write(tmp_path, 'profile = "reference-code"\n')),
                parse("--profile", "reference-code")):
        assert cfg.profile == "reference-code"
        d, lp, dp = cfg.controller.dmvd, cfg.controller.leader, cfg.controller.distributed
        # core/params.py REFERENCE_CODE (docs/configuration.md)
        assert d.voter_rule == "two-neighbours" and d.quality_floor is True
        assert lp.leader_hop == 1            # the code counts the leader as hop 1
        assert lp.collect_while_disseminating is True
        assert lp.r_op == 0.75               # share above 0.75
        assert lp.n_op == 11                 # "more than 10" opinions
        assert lp.role_mean_s == 5.0         # Exp(mean 50 ticks)
        assert dp.role_mean_s == 10.0        # Exp(mean 100 ticks)
        assert dp.relay_slots == 5
        assert dp.alpha_hold_s == 50.0       # 500 consecutive ticks below the threshold
        assert dp.alpha_update == "per-tick"  # once per received packet, every tick
        assert dp.virtual_opinion is True
        # what both agree on stays
        assert lp.hop_timeout_s == 5.0 and lp.tau_op_s == 10.0 and lp.k == 2
        assert lp.s_time_limit_s == 150.0 and lp.max_opinions == 20 and lp.max_hops == 30
        assert dp.relay_max_age_s == 5.0 and dp.gamma == 0.01
        assert cfg.controller.walk == Config().controller.walk
        assert cfg.arena == Config().arena and cfg.comm == Config().comm


def test_file_values_override_the_profile(tmp_path):
    path = write(tmp_path, 'profile = "reference-code"\n[leader]\nr_op = 0.9\n')
    cfg = load(path)
    assert cfg.controller.leader.r_op == 0.9
    assert cfg.controller.leader.n_op == 11          # the rest of the profile holds


# --------------------------------------------------------------------------- loading and errors


def test_full_toml_file_sets_every_section(tmp_path):
    path = write(tmp_path, """
strategy = "leader"
robots = 40
seed = 3
black = 0.34
max_time = 120
leader_id = 5
[walk]
straight_mean_s = 20.0
[dmvd]
voter_rule = "two-neighbours"
[leader]
k = 3
[distributed]
gamma = 0.02
[arena]
size = 6.0
[comm]
drop = 0.25
period = 2
[noise]
ground = 0.1
[decision]
hold_s = 20.0
""")
    cfg = load(path)
    assert (cfg.strategy, cfg.robots, cfg.seed, cfg.black) == ("leader", 40, 3, 0.34)
    assert cfg.max_time == 120.0 and isinstance(cfg.max_time, float) and cfg.max_ticks == 1200
    assert cfg.leader_id == 5
    assert cfg.controller.walk.straight_mean_s == 20.0
    assert cfg.controller.dmvd.voter_rule == "two-neighbours"
    assert cfg.controller.leader.k == 3 and cfg.controller.distributed.gamma == 0.02
    assert cfg.arena.size == 6.0 and cfg.comm == dataclasses.replace(cfg.comm, drop=0.25,
                                                                     period=2)
    assert cfg.noise.ground == 0.1 and cfg.decision.hold_s == 20.0


@pytest.mark.parametrize("text,key", [
    ("robts = 10\n", "robts"),
    ("[leader]\nn_opp = 10\n", "leader.n_opp"),
    ("[comm]\nrange = 1.0\nlatency = 2\n", "comm.latency"),
    ("[radio]\ndrop = 0.1\n", "radio"),
])
def test_unknown_key_names_key_and_file(tmp_path, text, key):
    path = write(tmp_path, text)
    with pytest.raises(ConfigError) as err:
        load(path)
    msg = str(err.value)
    assert key in msg and path in msg and "unknown" in msg


@pytest.mark.parametrize("text,key", [
    ("black = 1.5\n", "black"),
    ("black = -0.1\n", "black"),
    ('robots = "many"\n', "robots"),
    ("robots = 0\n", "robots"),
    ("robots = 10.5\n", "robots"),
    ('strategy = "voting"\n', "strategy"),
    ('profile = "fast"\n', "profile"),
    ("max_time = true\n", "max_time"),
    ("[comm]\ndrop = 2\n", "comm.drop"),
    ("[comm]\nperiod = 0\n", "comm.period"),
    ('[dmvd]\nvoter_rule = "majority"\n', "dmvd.voter_rule"),
    ("[dmvd]\nquality_floor = 1\n", "dmvd.quality_floor"),
    ("[leader]\nr_op = 80\n", "leader.r_op"),
    ('[leader]\nk = "two"\n', "leader.k"),
    ("[distributed]\ngamma = nan\n", "distributed.gamma"),
    # the built-ins' constraints sit beside their Params' fields (issue 29)
    ('[leader]\nelection = "sometimes"\n', "leader.election"),
    ('[distributed]\nalpha_update = "per-bout"\n', "distributed.alpha_update"),
    ("[distributed]\np_step = 1.5\n", "distributed.p_step"),
    ("[leader]\nfixed_s = -1\n", "leader.fixed_s"),
    ("[leader]\nn_op = 0\n", "leader.n_op"),
    ("[leader]\nfixed_s = 31\n", "leader.fixed_s"),
    ("leader = 3\n", "leader"),
    ("robots = 10\nleader_id = 10\n", "leader_id"),
])
def test_bad_value_names_key_and_file(tmp_path, text, key):
    path = write(tmp_path, text)
    with pytest.raises(ConfigError) as err:
        load(path)
    msg = str(err.value)
    assert repr(key) in msg and path in msg


def test_missing_or_invalid_file(tmp_path):
    with pytest.raises(ConfigError, match="not found"):
        load(str(tmp_path / "nope.toml"))
    path = write(tmp_path, "robots = = 3\n")
    with pytest.raises(ConfigError) as err:
        load(path)
    assert path in str(err.value)


# --------------------------------------------------------------------------- flags over the file


def test_cli_flags_override_the_file(tmp_path):
    path = write(tmp_path, 'strategy = "leader"\nrobots = 50\nseed = 3\nblack = 0.34\n'
                           'max_time = 100\n[comm]\ndrop = 0.2\n')
    cfg = parse("--config", path)
    assert (cfg.strategy, cfg.robots, cfg.seed, cfg.black, cfg.max_time) == \
        ("leader", 50, 3, 0.34, 100.0)
    cfg = parse("--config", path, "--robots", "20", "--seed", "9", "--black", "0.48",
                "--max-time", "30", "--strategy", "swarm")
    assert (cfg.strategy, cfg.robots, cfg.seed, cfg.black, cfg.max_time) == \
        ("swarm", 20, 9, 0.48, 30.0)
    assert cfg.comm.drop == 0.2                      # untouched keys of the file stay


def test_profile_flag_applies_under_a_file(tmp_path):
    path = write(tmp_path, "robots = 30\n[leader]\nk = 3\n")
    cfg = parse("--config", path, "--profile", "reference-code")
    assert cfg.profile == "reference-code" and cfg.robots == 30
    assert cfg.controller.leader.k == 3              # the file still wins over the profile
    assert cfg.controller.leader.n_op == 11


def test_bad_flag_value_names_key():
    with pytest.raises(ConfigError, match="'black'"):
        parse("--black", "1.5")
    with pytest.raises(ConfigError, match="'leader_id'"):
        parse("--robots", "10", "--leader-id", "12")


def test_config_round_trips_through_a_dict():
    cfg = build({"profile": "reference-code", "strategy": "leader", "robots": 30,
                 "comm": {"drop": 0.1}, "leader": {"k": 3}, "tick_rate": 10})
    again = from_dict(to_dict(cfg))
    assert again == cfg
    assert from_dict(to_dict(Config())) == Config()
