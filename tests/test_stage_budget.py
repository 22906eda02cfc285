"""The per-cycle budget (record/stage_budget.py): every tick of a cycle charged to the stage
current at the time, the stages of a cycle adding up to the cycle, the statistics over cycles."""
from exohil.record.stage_budget import NullBudget, StageBudget


class Clock:
    def __init__(self):
        self.t = 0

    def __call__(self):
        return self.t


def test_each_stage_is_charged_the_time_it_was_current_and_the_stages_add_up_to_the_cycle():
    clock = Clock()
    b = StageBudget(("wait", "work", "send"), clock=clock)
    for cycle in range(5):
        clock.t += 1_000                     # charged to whatever was current: wait
        assert b.enter(1) == 0
        clock.t += 3_000 * (cycle + 1)       # work
        was = b.enter(2)
        clock.t += 500                       # send
        b.enter(was)
        clock.t += 2_000                     # work again
        b.enter(0)
        clock.t += 250                       # wait, until the boundary
        b.cycle_done()
    rows = b.rows.array()
    assert rows.tolist()[0] == [1_250, 5_000, 500]              # the wait up to the boundary is this cycle's
    assert rows.tolist()[1] == [1_250, 8_000, 500]
    s = b.summary(skip=1)
    assert s["cycles"] == 4
    assert s["stages_us"]["work"]["median"] == 12.5 and s["stages_us"]["send"]["p99"] == 0.5
    assert s["cycle_us"]["mean"] == sum(v["mean"] for v in s["stages_us"].values())


def test_no_cycle_closed_gives_an_empty_summary_and_the_null_budget_keeps_nothing():
    assert StageBudget(("a",)).summary()["cycles"] == 0
    n = NullBudget()
    n.enter(3)
    n.cycle_done()
    assert n.summary() == {"cycles": 0, "stages_us": {}}
