import numpy as np
import pytest

from truebox.generator.emit.splits import SplitRule, SplitRuleError, parse_split_rule


def test_capture_rule_puts_a_capture_in_one_split_and_is_stable():
    rule = parse_split_rule("capture:train=0.5,test=0.5")
    t = np.linspace(0, 100, 1001)
    got = {f"c{i}": set(rule.assign(f"c{i}", t).tolist()) for i in range(40)}
    assert all(len(s) == 1 for s in got.values())
    assert {next(iter(s)) for s in got.values()} == {"train", "test"}  # 40 captures hit both
    # adding captures never moves an existing one
    assert parse_split_rule("capture:train=0.5,test=0.5").assign("c3", t[:5]).tolist() == [next(iter(got["c3"]))] * 5


def test_block_rule_drops_guard_bands_between_splits():
    rule = parse_split_rule("block:block_s=10,gap_s=2,train=0.5,test=0.5", seed=3)
    t = np.arange(0, 200, 0.1)
    sp = rule.assign("cap", t)
    kept = np.array([s is not None for s in sp])
    assert {s for s in sp if s is not None} == {"train", "test"}
    # frames of different splits are never closer than two guard bands
    tk, sk = t[kept], sp[kept]
    change = np.flatnonzero(sk[1:] != sk[:-1])
    assert change.size > 0
    assert np.all(tk[change + 1] - tk[change] >= 4.0 - 1e-9)
    # inside a block the split is constant, and blocks of one split keep their boundary frames
    blocks = np.floor(t / 10).astype(int)
    for b in np.unique(blocks):
        assert len({s for s in sp[blocks == b] if s is not None}) <= 1


def test_seed_changes_the_draw():
    t = np.zeros(1)
    a = [parse_split_rule("capture:a=0.5,b=0.5", seed=0).assign(f"c{i}", t)[0] for i in range(32)]
    b = [parse_split_rule("capture:a=0.5,b=0.5", seed=1).assign(f"c{i}", t)[0] for i in range(32)]
    assert a != b


@pytest.mark.parametrize(
    "text, message",
    [
        ("random", "expected it to start with one of"),
        ("capture:train=0.5", "must sum to 1"),
        ("capture:train=0.5,test=x", "must be a number"),
        ("capture:block_s=3,train=1", "applies to the block rule only"),
        ("capture:train", "expected key=value"),
    ],
)
def test_bad_rules_are_explained(text, message):
    with pytest.raises(SplitRuleError, match=message):
        parse_split_rule(text)


def test_single_rule_and_describe():
    rule = parse_split_rule("single:all")
    assert rule.assign("c", np.arange(3)).tolist() == ["all"] * 3
    assert "within 10 s of a boundary" in SplitRule(kind="block").describe()
