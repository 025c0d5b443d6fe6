"""Installation files that are wrong (issue 18): every one refused with exit 2 and one line on
stderr naming the file and the problem, never a traceback and never a silently wrong default."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from wind_node import cli
from wind_node.io.config import ConfigError, load_config, load_sigmas

ROOT = Path(__file__).resolve().parents[2]
BASE = (ROOT / 'config' / 'caravan-boom.yaml').read_text()


def _with(tmp_path, text, name='inst.yaml'):
    path = tmp_path / name
    path.write_text(text) if isinstance(text, str) else path.write_bytes(text)
    return path


def _param(line):
    """The Caravan file with ``line`` added to the wind node's parameters."""
    return BASE.replace('ros__parameters:\n', f'ros__parameters:\n    {line}\n', 1)


def _set(key, value):
    """The Caravan file with parameter ``key`` set to ``value`` (text)."""
    lines = []
    for ln in BASE.splitlines():
        if ln.strip().startswith(f'{key}:'):
            ln = ln[: ln.index(key)] + f'{key}: {value}'
        lines.append(ln)
    out = '\n'.join(lines) + '\n'
    assert f'{key}: {value}' in out
    return out


def _refused(capsys, path, *needles):
    """`windcomp process` with the file: exit 2, one stderr line naming the file and ``needles``."""
    rc = cli.main(
        [
            'process',
            str(path.parent / 'no-recording'),
            '--config',
            str(path),
            '--out',
            str(path.parent / 'out'),
        ]
    )
    err = capsys.readouterr().err
    assert rc == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and str(path) in lines[0] and 'Traceback' not in err, err
    for needle in needles:
        assert needle in lines[0], lines[0]
    assert not (path.parent / 'out').exists()
    return lines[0]


def test_misspelt_key_is_refused_with_a_did_you_mean(tmp_path, capsys):
    text = BASE.replace('heading_offset_deg:', 'heading_offset:')
    line = _refused(
        capsys,
        _with(tmp_path, text),
        'unknown parameter wind_node.heading_offset',
        'did you mean heading_offset_deg?',
    )
    assert line


def test_unknown_key_without_a_near_name(tmp_path, capsys):
    _refused(capsys, _with(tmp_path, _param('zzqq: 1')), 'unknown parameter wind_node.zzqq')


def test_known_runtime_and_uncertainty_keys_pass(tmp_path):
    text = _param('max_wait_s: 0.2\n    uncertainty:\n      q_c: 2.0')
    load_config(_with(tmp_path, text))
    assert load_sigmas(tmp_path / "inst.yaml").q_c == 2.0


def test_duplicated_key(tmp_path, capsys):
    text = _param('lever_arm: [0.0, 0.0, 0.0]')  # the file has its own lever_arm further down
    _refused(capsys, _with(tmp_path, text), "duplicated key 'lever_arm'", 'first at line')


@pytest.mark.parametrize(
    'key, value, needle',
    [
        ('max_flow_angle_deg', '0', 'max_flow_angle_deg'),
        ('max_flow_angle_deg', '-5', 'max_flow_angle_deg'),
        ('k_factor', '[1.0e-6, 0.0]', 'k_factor'),
        ('temperature_recovery', '0', 'temperature_recovery'),
        ('lever_arm', '[[1, 2], 3, 4]', 'lever_arm must be a list of numbers'),
        ('pressure_delay_s', '1' + '0' * 400, 'number too large'),
        ('lever_arm', '[1e400, 0, 0]', 'lever_arm'),
    ],
)
def test_nonsense_values(tmp_path, capsys, key, value, needle):
    _refused(capsys, _with(tmp_path, _set(key, value)), needle)


def test_flow_angle_models_with_zero_coefficients(tmp_path, capsys):
    aventech = (ROOT / 'config' / 'aimms20-wingpod.yaml').read_text()
    import re

    zero = re.sub(r'aventech_coefficients:.*', 'aventech_coefficients: [0, 0, 0, 0, 0, 0, 0, 0, 0]', aventech)
    _refused(capsys, _with(tmp_path, zero), 'aventech_coefficients')
    ncar = (ROOT / 'config' / 'ncar-gv.yaml').read_text()
    zero = re.sub(r'radome_alpha:.*', 'radome_alpha: [0.0, 0.0, 0.0]', ncar)
    assert zero != ncar
    _refused(capsys, _with(tmp_path, zero, 'ncar.yaml'), 'radome')


def test_exponent_without_a_dot_is_a_number(tmp_path):
    inst = load_config(_with(tmp_path, _set('stagnation_loss', '1e-4')))
    assert inst.stagnation_loss == 1e-4
    inst = load_config(_with(tmp_path, _set('stagnation_loss', '2E-3')))
    assert inst.stagnation_loss == 2e-3


def test_uncertainty_not_a_mapping(tmp_path, capsys):
    _refused(capsys, _with(tmp_path, _param('uncertainty: [1, 2]')), 'uncertainty')


def test_non_utf8_file(tmp_path, capsys):
    _refused(capsys, _with(tmp_path, BASE.encode() + b'\n# caf\xe9\n'), 'not UTF-8')


def test_alias_bomb_and_deep_nesting_are_refused_quickly(tmp_path, capsys):
    bomb = ['wind_node:', '  ros__parameters:', '    a0: &a0 ["lol","lol","lol","lol","lol"]']
    for i in range(1, 12):
        prev = f'*a{i - 1}'
        bomb.append(f'    a{i}: &a{i} [{", ".join([prev] * 9)}]')
    t = time.perf_counter()
    _refused(capsys, _with(tmp_path, '\n'.join(bomb) + '\n'), 'alias')
    deep = 'wind_node:\n  ros__parameters:\n    x: ' + '[' * 5000 + ']' * 5000 + '\n'
    _refused(capsys, _with(tmp_path, deep, 'deep.yaml'), 'nested deeper')
    assert time.perf_counter() - t < 2.0


def test_scalar_alias_still_allowed(tmp_path):
    text = _set('alpha_offset_deg', '&off 0.5').replace('beta_offset_deg: 0.0', 'beta_offset_deg: *off')
    if 'beta_offset_deg: *off' not in text:
        pytest.skip('the base file writes beta_offset_deg differently')
    inst = load_config(_with(tmp_path, text))
    assert inst.alpha_offset_deg == inst.beta_offset_deg == 0.5


def test_config_error_is_one_line(tmp_path):
    with pytest.raises(ConfigError) as exc:
        load_config(_with(tmp_path, _set('lever_arm', '[' + ', '.join(['1'] * 500) + ']')))
    assert '\n' not in str(exc.value) and len(str(exc.value)) < 400
