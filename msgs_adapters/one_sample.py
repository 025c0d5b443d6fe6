"""Message payloads of a few live samples, converted and encoded on Python floats.

``convert`` + ``cdr`` turn physics columns into message columns and encode them as arrays: the
right shape for a batch, but at one sample a read (the live graph at 100 Hz) numpy's set-up is
most of the cost. These functions do the same frame conversions (``convert.streams_to_columns``,
``convert.air_to_columns``: the same operations in the same order) on Python floats and pack each
message with one ``struct`` call (``ros.FixedEncoder``); the payloads are byte-identical to
``cdr.encode`` of ``convert``'s columns (tests/msgs_adapters/test_one_sample.py). Frames: the
inputs are physics records (NED, FRD, Euler angles in rad, kelvin), the payloads ROS (ENU, FLU,
quaternions, deg C), as everywhere in ``msgs_adapters``.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence

from msgs_adapters.convert import PROBE_TOPICS, T0_C, UA_COV, WIND_COV
from msgs_adapters.ros import fixed_encoder
from msgs_adapters.topics import topic_spec
from wind_node.physics.frames import quat_enu_flu_from_euler

# reads (or batches) of up to this many samples take these functions; more take the numpy path
ONE_SAMPLE_MAX = 4
IMU = '/ins/imu'
VEL = '/ins/velocity'
FIX = '/ins/fix'
_ZERO9 = [0.0] * 9
_UNKNOWN9 = [-1.0] + [0.0] * 8  # REP-145: no estimate of this field
# known_rates of an INS record: rates and acceleration given / neither / rates from the attitude
# series, acceleration unknown (io.parsers.ins_assembly makes them)
RATES_GIVEN, RATES_UNKNOWN, RATES_FROM_ATTITUDE = 1, 0, 2


_ENCODERS: dict = {}  # (topic, frame_id or None) -> encode function


def _encoder(topic: str, frames):
    frame = frames.get(topic) if frames is not None else None
    enc = _ENCODERS.get((topic, frame))
    if enc is None:
        spec = topic_spec(topic)
        enc = _ENCODERS[(topic, frame)] = fixed_encoder(
            spec.msgtype, spec.frame_id if frame is None else frame
        ).encode
    return enc


def ins_payloads(
    records: dict,
    known_rates: Sequence[int] | None = None,
    known_vd: Sequence[int] | None = None,
    frames: Mapping[str, str] | None = None,
) -> dict:
    """{topic: [payload per sample]} of the INS records ({'/ins/imu': attitude record,
    '/ins/velocity': velocity record, '/ins/fix': fix record}, each ``t_ns`` + its stream's columns
    as sequences, or None). ``known_rates`` / ``known_vd``: per sample, 0 where the source gave no
    body rates / no vertical velocity (the first covariance element of the field is then -1, as
    the INS driver marks it); ``known_rates`` RATES_FROM_ATTITUDE (2): rates from the attitude
    series, the acceleration unknown. ``frames``: {topic: frame_id} (default the contract's)."""
    out = {}
    att = records.get(IMU)
    if att:
        enc = _encoder(IMU, frames)
        pays = []
        for i, t in enumerate(att['t_ns']):
            x, y, z, w = quat_enu_flu_from_euler(
                att['roll'][i], att['pitch'][i], att['heading'][i], scalar=True
            )
            known = RATES_GIVEN if known_rates is None else known_rates[i]
            rate_cov = _UNKNOWN9 if known == RATES_UNKNOWN else _ZERO9
            acc_cov = _ZERO9 if known == RATES_GIVEN else _UNKNOWN9
            pays.append(
                enc(
                    t,
                    [
                        x,
                        y,
                        z,
                        w,
                        *_ZERO9,
                        att['p'][i],
                        -att['q'][i],
                        -att['r'][i],
                        *rate_cov,
                        att['a_x'][i],
                        -att['a_y'][i],
                        -att['a_z'][i],
                        *acc_cov,
                    ],
                )
            )
        out[IMU] = pays
    vel = records.get(VEL)
    if vel:
        enc = _encoder(VEL, frames)
        pays = []
        for i, t in enumerate(vel['t_ns']):
            cov = [0.0] * 36
            cov[21] = cov[28] = cov[35] = -1.0  # angular part unused
            if known_vd is not None and known_vd[i] == 0:
                cov[14] = -1.0
            pays.append(enc(t, [vel['v_e'][i], vel['v_n'][i], -vel['v_d'][i], 0.0, 0.0, 0.0, *cov]))
        out[VEL] = pays
    fix = records.get(FIX)
    if fix:
        enc = _encoder(FIX, frames)
        out[FIX] = [
            enc(t, [0, 1, fix['lat'][i], fix['lon'][i], fix['alt'][i], *_ZERO9, 0])
            for i, t in enumerate(fix['t_ns'])
        ]
    return out


def probe_payloads(scan: dict, topics: Iterable[str], frames: Mapping[str, str] | None = None) -> dict:
    """{topic: [payload per sample]} of the probe driver's topics in ``topics`` from its read's
    record (``t_ns``, p_si, q_ci, dp_alpha, dp_beta in Pa; 'temperature' / 'humidity': their
    records, ``T_total`` in K, ``rh`` 0-1): what ``cdr.encode`` of ``streams_to_columns``' columns
    gives (variances 0: unknown)."""
    out = {}
    for topic in topics:
        enc = _encoder(topic, frames)
        name = PROBE_TOPICS.get(topic)
        if name is not None:
            out[topic] = [enc(t, [v, 0.0]) for t, v in zip(scan['t_ns'], scan[name])]
        elif topic == '/air/total_temperature':
            rec = scan['temperature']
            out[topic] = [enc(t, [v - T0_C, 0.0]) for t, v in zip(rec['t_ns'], rec['T_total'])]
        elif topic == '/air/relative_humidity':
            rec = scan['humidity']
            out[topic] = [enc(t, [v, 0.0]) for t, v in zip(rec['t_ns'], rec['rh'])]
        else:
            raise ValueError(f'{topic}: not a topic of the probe driver')
    return out


def _cov6(air, i, elements):
    """convert._air_columns' 6x6 covariance (rows of 6) of sample i: (index pairs, key, sign)."""
    row = [0.0] * 36
    for (a, b), key, sign in elements:
        col = air.get(key)
        if col is not None:
            v = float(col[i])
            if sign < 0:
                v = -1.0 * v  # convert multiplies by the sign (a NaN keeps its sign bit)
            row[6 * a + b] = row[6 * b + a] = v
    row[21] = row[28] = row[35] = -1.0
    return row


def output_payloads(air: dict, topics: Iterable[str], frames: Mapping[str, str] | None = None) -> dict:
    """{topic: [payload per sample]} of the output topics in ``topics`` from the estimator's
    ``air`` columns (``t_ns`` and OUTPUT_KEYS, the covariance keys when computed; sequences of a
    few samples): what ``cdr.encode(convert.air_to_columns(air))`` gives, sample by sample."""
    t_ns = [int(t) for t in air['t_ns']]
    out = {}

    def f(key, i):
        return float(air[key][i])

    def var(key, i):
        col = air.get(key)
        return 0.0 if col is None else float(col[i])

    for topic in topics:
        enc = _encoder(topic, frames)
        if topic == '/wind':
            out[topic] = [
                enc(t, [f('u', i), f('v', i), f('w', i), 0.0, 0.0, 0.0, *_cov6(air, i, WIND_COV)])
                for i, t in enumerate(t_ns)
            ]
        elif topic == '/air_data/flow':
            out[topic] = [enc(t, [f('tas', i), f('alpha', i), f('beta', i)]) for i, t in enumerate(t_ns)]
        elif topic == '/air_data/velocity':
            out[topic] = [
                enc(t, [f('ua_x', i), -f('ua_y', i), -f('ua_z', i), 0.0, 0.0, 0.0, *_cov6(air, i, UA_COV)])
                for i, t in enumerate(t_ns)
            ]
        elif topic == '/air_data/static_pressure':
            out[topic] = [enc(t, [f('p_s', i), var('var_p_s', i)]) for i, t in enumerate(t_ns)]
        elif topic == '/air_data/dynamic_pressure':
            out[topic] = [enc(t, [f('q_c', i), var('var_q_c', i)]) for i, t in enumerate(t_ns)]
        elif topic == '/air_data/static_temperature':
            out[topic] = [enc(t, [f('T_s', i) - T0_C, var('var_T_s', i)]) for i, t in enumerate(t_ns)]
        else:
            raise ValueError(f'{topic}: not an output topic of the estimator')
    return out
