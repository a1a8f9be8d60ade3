"""Two independent per-wheel controllers on e = w_d - w_meas (PID and FLC, float and fixed),
and the float boundary of the fixed state-feedback controllers (LQR, LQI).

One wrapper per arithmetic, shared by every per-wheel controller: a wheel object has
`step(e) -> u`, `reset()` and a `saturated` flag.
"""
from __future__ import annotations

from .fixed import INT32_MAX as HI
from .fixed import INT32_MIN as LO
from .fixed import dequantize_voltages, quantize, quantize_measurement, reset_inputs, reset_outputs
from .signals import STATUS_OK, STATUS_SATURATED, Measurement, MeasurementQ, Voltages, VoltagesQ, WheelRef, WheelRefQ


class WheelPair:
    """Float: volts out."""

    __slots__ = ("p", "out", "right", "left")

    def __init__(self, p, right, left) -> None:
        self.p = p
        self.out = Voltages()
        self.right = right
        self.left = left

    def reset(self) -> None:
        self.right.reset()
        self.left.reset()
        self.out.v_r = 0.0
        self.out.v_l = 0.0
        self.out.status = STATUS_OK

    def step(self, m: Measurement, ref: WheelRef) -> Voltages:
        out = self.out
        out.v_r = self.right.step(ref.w_r - m.w_r)
        out.v_l = self.left.step(ref.w_l - m.w_l)
        out.status = STATUS_SATURATED if (self.right.saturated or self.left.saturated) else STATUS_OK
        return out


class WheelPairQ:
    """Fixed point: `step_q` on integers; `step` quantizes at the boundary as the ADC would."""

    __slots__ = ("q", "out", "out_q", "right", "left", "_m", "_r")

    def __init__(self, q, right, left) -> None:
        self.q = q
        self.out = Voltages()
        self.out_q = VoltagesQ()
        self.right = right
        self.left = left
        self._m = MeasurementQ()
        self._r = WheelRefQ()

    def reset(self) -> None:
        self.right.reset()
        self.left.reset()
        reset_outputs(self.out, self.out_q)
        reset_inputs(self._m, self._r)

    def step_q(self, m: MeasurementQ, r: WheelRefQ) -> VoltagesQ:
        out, right, left = self.out_q, self.right, self.left
        e_r = r.w_r - m.w_r
        e_l = r.w_l - m.w_l
        # sat32 inline (a call costs more than the test)
        out.v_r = right.step(e_r if LO <= e_r <= HI else (HI if e_r > 0 else LO))
        out.v_l = left.step(e_l if LO <= e_l <= HI else (HI if e_l > 0 else LO))
        out.status = STATUS_SATURATED if (right.saturated or left.saturated) else STATUS_OK
        return out

    def step(self, m: Measurement, ref: WheelRef) -> Voltages:
        q = self.q
        mq, rq = self._m, self._r
        mq.w_r = quantize(m.w_r, q.speed_frac)
        mq.w_l = quantize(m.w_l, q.speed_frac)
        rq.w_r = quantize(ref.w_r, q.speed_frac)
        rq.w_l = quantize(ref.w_l, q.speed_frac)
        return dequantize_voltages(self.out, self.step_q(mq, rq), q.volt_frac)


class StateFeedbackQ:
    """`step` of a fixed controller on the whole measurement (speeds and currents): quantize the
    inputs as the ADC would, run the integer `step_q`, dequantize the voltages. The subclass
    provides q (speed_frac, current_frac, volt_frac), out, the input records _m, _r and step_q."""

    __slots__ = ()

    def step(self, m: Measurement, ref: WheelRef) -> Voltages:
        q = self.q
        mq, rq = self._m, self._r
        quantize_measurement(mq, m, q.speed_frac, q.current_frac)
        rq.w_r = quantize(ref.w_r, q.speed_frac)
        rq.w_l = quantize(ref.w_l, q.speed_frac)
        return dequantize_voltages(self.out, self.step_q(mq, rq), q.volt_frac)
