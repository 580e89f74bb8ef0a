"""The batch engine stopped at control instants (issue 19 item 1, the vectorised part):
``BatchSession`` steps N plants one control period per call with given valve commands (the
compiled loop in between) and returns what the sensors give; ``run_tasks(..., controller=)``
with a vectorised controller calls its ``step`` once per control period for a whole shard.

Checks: a session's records equal the single runs' of the same controller bit for bit
(perfect and imperfect sensors, a member restarted mid-run), the residual mode with a zero
residual equals our batch's p+ff+hinf-dob bit for bit, the vectorised controller equals N
single calls to 1e-9, a user's vectorised P + FF equals our p+ff batch record to 1e-9, and a
controller without the protocol or returning NaN is refused / stopped saying where."""

import numpy as np
import pytest

from excavator_mj import JOINTS
from excavator_mj.errors import UserError
from excavator_mj.plant.batch import BatchSession, BatchSimulator
from excavator_mj.plant.sim import Simulator
from excavator_mj.studies.batch_runner import run_tasks
from excavator_mj.synthesis.controllers import feedforward_coefficients, make_controller
from excavator_mj.synthesis.design import load_design
from excavator_mj.task import runner
from excavator_mj.task.runner import run_task
from excavator_mj.task.scenario import load_scenario, scenario_params

PATH = {"trajectory.duration": 0.8, "trajectory.hold": 0.1}  # s: short paths, the suite's budget


def _scn(**over):
    return load_scenario(None, {**PATH, **over})


def _parts(scn, period=1e-3):
    sim = Simulator(scenario_params(scn))
    ref = runner.build_reference(scn, sim, period)
    return sim, ref, runner.build_load(scn, ref, sim.dt)


class PD:
    """A single-plant PD on the reference with a pressure term (every sensed signal is used)."""

    period = 0.01

    def __init__(self, reference):
        self.r = reference

    def reset(self, t, q, qd=None, p1=None, p2=None):
        self.q0 = np.array(q)

    def step(self, t, q, qd, p1, p2):
        th = self.r.theta[self.r.index(t)]
        self.ref = th
        return np.clip(12.0 * (th - q) - 0.2 * qd + 1e-9 * (p1 - p2), -1.0, 1.0)


class VecPD:
    """The same PD for the n plants of a shard at once (the vectorised protocol)."""

    vectorized = True
    period = 0.01

    def __init__(self, references):
        self.theta = np.stack([r.theta for r in references])  # (n, K, 3), one grid for all
        self.grid = references[0].period
        self.calls = 0

    def reset(self, t, q, qd, p1, p2):
        assert q.shape == (self.theta.shape[0], 3)

    def step(self, t, q, qd, p1, p2):
        self.calls += 1
        k = min(max(int(round(t / self.grid)), 0), self.theta.shape[1] - 1)
        th = self.theta[:, k]
        self.ref = th
        return np.clip(12.0 * (th - q) - 0.2 * qd + 1e-9 * (p1 - p2), -1.0, 1.0)


def _same(a, b, fields=None, atol=0.0):
    for f in fields or a:
        x, y = np.asarray(a[f]), np.asarray(b[f])
        assert x.shape == y.shape, f
        if atol == 0.0:
            assert np.array_equal(x, y, equal_nan=True), f
        else:
            # 1e-9 relative (pressures are ~1e7 Pa) or absolute
            assert np.allclose(x, y, rtol=atol, atol=atol, equal_nan=True), (f, np.nanmax(np.abs(x - y)))


def _period(ses, ctls, s):
    """One control period, one single-plant controller per member (Simulator.run's calls)."""
    t = ses.time
    u = np.array([c.step(t[k], *np.split(s[k].copy(), 4)) for k, c in enumerate(ctls)])
    return ses.advance(u, ref=np.array([c.ref for c in ctls]))


def _drive(ses, ctls):
    """Run a session to its end."""
    s = ses.start()
    for k, c in enumerate(ctls):
        c.reset(0.0, *np.split(ses.reset_sensed[k].copy(), 4))
    while ses.running.any():
        s = _period(ses, ctls, s)


@pytest.mark.parametrize("sensors", [{}, {"sensors.latency": 0.003, "sensors.angle_noise": 2e-4,
                                          "sensors.angle_resolution": 1e-4, "sensors.pressure_noise": 2e4,
                                          "sensors.seed": 7}])
def test_a_session_reproduces_the_single_runs_bit_for_bit(sensors):
    scn = _scn(**sensors)
    sim, ref, load = _parts(scn)
    single = sim.run(ref.duration, q0=ref.theta[0], controller=PD(ref), f_ext=load)
    batch = BatchSimulator([sim.params] * 2, nthread=1)
    ses = BatchSession(batch, PD.period, ref.duration, q0=[ref.theta[0]] * 2, loads=[load, None])
    _drive(ses, [PD(ref), PD(ref)])
    assert ses.error(0) is None and ses.rows[0] == single.n_samples
    _same(single, ses.record(0))
    assert not np.array_equal(ses.record(1)["q"], single["q"])  # the unloaded member differs


def test_a_restarted_member_runs_its_episode_again_while_the_other_runs_on():
    scn = _scn(**{"sensors.latency": 0.002, "sensors.angle_noise": 1e-4, "sensors.seed": 3})
    sim, ref, load = _parts(scn)
    single = sim.run(ref.duration, q0=ref.theta[0], controller=PD(ref), f_ext=load)
    ses = BatchSession(BatchSimulator([sim.params] * 2, nthread=1), PD.period, ref.duration,
                       q0=[ref.theta[0]] * 2, loads=[load, load])
    ctls = [PD(ref), PD(ref)]
    s = ses.start()
    for k, c in enumerate(ctls):
        c.reset(0.0, *np.split(ses.reset_sensed[k].copy(), 4))
    for j in range(23):  # member 1 starts over at its 23rd period, member 0 runs on
        s = _period(ses, ctls, s)
    s = ses.restart([1])
    ctls[1] = PD(ref)
    ctls[1].reset(0.0, *np.split(ses.reset_sensed[1].copy(), 4))
    while ses.running[1]:
        s = _period(ses, ctls, s)
    _same(single, ses.record(0))
    _same(single, ses.record(1))


def test_the_residual_mode_with_zero_residual_is_our_dob_bit_for_bit():
    scn = _scn()
    des = load_design("tuned.toml")
    sim, ref, load = _parts(scn, des.period)
    batch = BatchSimulator([sim.params] * 2, nthread=1)
    ours = batch.run(ref.duration, q0=[ref.theta[0]] * 2, controllers=[
        make_controller("p+ff+hinf-dob", des, reference=ref, period=des.period) for _ in range(2)], loads=[load] * 2)
    ses = BatchSession(batch, 0.02, ref.duration, q0=[ref.theta[0]] * 2, loads=[load] * 2, controllers=[
        make_controller("p+ff+hinf-dob", des, reference=ref, period=des.period) for _ in range(2)])
    ses.start()
    while ses.running.any():
        ses.advance(np.zeros((2, 3)))
    for k in range(2):
        _same(ours[k].record, ses.record(k))
    # a residual moves the valves: the command is sat(u_dob + residual) (then the observers, seeing
    # the applied command, let the two members part)
    ses2 = BatchSession(batch, 0.02, 0.1, q0=[ref.theta[0]] * 2, loads=[load] * 2, controllers=[
        make_controller("p+ff+hinf-dob", des, reference=ref, period=des.period) for _ in range(2)])
    ses2.start()
    ses2.advance(np.array([[0.1, 0.0, 0.0], [0.0] * 3]))
    d = ses2.record(0)["command"] - ses2.record(1)["command"]
    assert d[0] == pytest.approx([0.1, 0.0, 0.0], abs=1e-12) and np.all(np.abs(d[:, 0]) > 0.05)


def test_a_vectorised_controller_equals_n_single_calls():
    scns = [_scn(**{"disturbance.amplitude": a, "plant.payload_kg": m}) for a, m in ((0.0, 0.0), (5e3, 200.0),
                                                                                    (9e3, 0.0))]
    made = []

    def factory(references):
        made.append(VecPD(references))
        return made[-1]

    factory.vectorized = True
    vec = run_tasks(scns, controller=factory, label="vec PD", nthread=1)
    assert len(made) == 1 and made[0].calls == round(scns[0]["trajectory"]["duration"] / 0.01) + 11  # one per period
    for scn, v in zip(scns, vec):
        one = run_task(scn, controller=PD, label="PD")
        assert v.error is None and v.kind == "user" and v.label == "user (vec PD)"
        _same(one.record, v.record, atol=1e-9)
        assert v.metrics["tip_error_max_m"] == pytest.approx(one.metrics["tip_error_max_m"], abs=1e-9)


def test_run_task_takes_a_vectorised_controller_on_one_plant():
    scn = _scn(**{"disturbance.amplitude": 7e3})
    one = run_task(scn, controller=PD, label="PD")
    vec = run_task(scn, controller=VecPD, label="vec PD")
    assert vec.error is None and vec.kind == "user" and vec.record.meta["controller"] == "vec PD"
    _same(one.record, vec.record, atol=1e-9)


class VecPFF:
    """P + FF written from the paper design's numbers for n plants at once (tests/test_user_controller.py's
    MyPFF, vectorised): u = kp (θ_r − θ) + P_n⁻¹ θ_r on deviations from the start pose."""

    vectorized = True

    def __init__(self, references, design="paper.toml"):
        d = load_design(design)
        self.period = d.period
        self.r = references
        self.kp = np.array([d[j].kp for j in JOINTS])
        self.ff = np.array([feedforward_coefficients(d[j].plant)[0] for j in JOINTS])

    def reset(self, t, q, qd, p1, p2):
        self.q0 = q.copy()

    def step(self, t, q, qd, p1, p2):
        r = self.r[0]
        k = min(max(int(round(t / r.period)), 0), len(r.t) - 1)
        th = np.stack([x.theta[k] for x in self.r])
        thd = np.stack([x.theta_d[k] for x in self.r])
        thdd = np.stack([x.theta_dd[k] for x in self.r])
        u = self.kp * (th - q) + self.ff[:, 0] * (th - self.q0) + self.ff[:, 1] * thd + self.ff[:, 2] * thdd
        return np.clip(u, -1.0, 1.0)


def test_a_user_vectorised_pff_equals_our_pff_batch_record():
    scns = [_scn(**{"disturbance.amplitude": a}) for a in (2e3, 6e3)]
    ours = run_tasks([(scn, "p+ff", "paper.toml") for scn in scns], nthread=1)
    mine = run_tasks(scns, controller=VecPFF, nthread=1)
    for a, b in zip(ours, mine):
        assert b.error is None
        _same(a.record, b.record, fields=("q", "qd", "tip", "command", "p1", "p2", "f_ext"), atol=1e-9)


def test_a_vectorised_controller_without_step_or_returning_nan_is_refused_or_stopped():
    class NoStep:
        vectorized = True
        period = 0.01

        def __init__(self, references):
            pass

        def reset(self, *a):
            pass

    with pytest.raises(UserError, match=r"has no step\(\) method"):
        run_tasks([_scn()], controller=NoStep)

    class GoesNaN(VecPD):
        def step(self, t, q, qd, p1, p2):
            u = super().step(t, q, qd, p1, p2)
            if t >= 0.3:
                u[1, 2] = np.nan
            return u

    runs = run_tasks([_scn(), _scn()], controller=GoesNaN, nthread=1)
    assert runs[0].error is None
    assert "step 31 (t = 0.3000 s)" in runs[1].error and "3 finite valve commands" in runs[1].error
    assert runs[1].record["t"][-1] == pytest.approx(0.3 - 5e-4)
