"""Seeded fuzz of the vehicle files: every mutation is either analysed with finite
figures or refused with one line naming the file (exit status 2), never a traceback.

Mutations of the shipped files in ``config/vehicles/``: structural (deep nesting, wrong
types, missing, extra and duplicate keys, aliases and alias bombs, truncation, binary
junk, unicode) and numeric (huge, tiny, negative and non-finite numbers, 400-digit
integers, long strings, scaled values, module counts past the limit). They run through
the loader in-process (all of them) and through the installed ``modular-vtol analyze
--json`` (a sample). The outcome counts print with ``pytest -s``.
"""

from __future__ import annotations

import copy
import json
import math
import random
import subprocess
from collections import Counter
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import pytest
import yaml

from modular_vtol_model.analysis.attainable import MAX_EXACT_SET_MODULES
from modular_vtol_model.errors import ConfigError
from modular_vtol_model.model.config import MAX_MODULES, load_vehicle
from modular_vtol_sim.cli.commands.analyze import full_report

REPO = Path(__file__).resolve().parents[2]
VEHICLES = REPO / 'config' / 'vehicles'
EXECUTABLE = REPO / '.venv' / 'bin' / 'modular-vtol'
SEED = 20261215
N_MUTATIONS = 360
N_CLI_SAMPLES = 20
NO_DISTURBANCE = {
    'disturbance_force': [0.0, 0.0, 0.0],
    'disturbance_torque': [0.0, 0.0, 0.0],
    'payload_offset_z': 0.0,
    'payload_search_limit': None,
}

#: Values planted in place of a field: wrong types, extremes, non-finite, long, unicode.
ODD_VALUES: list[Any] = [
    1e300,
    -1e300,
    1e-320,
    0,
    -1,
    -0.0,
    float('nan'),
    float('inf'),
    -float('inf'),
    10**400,
    -(10**400),
    2**63,
    'x' * 100_000,
    'm\u00e4ss \u2028 \U0001f681',
    '',
    None,
    True,
    False,
    [],
    {},
    [1, 2],
    [[[[[[1]]]]]],
    {'a': {'b': 1}},
    3.0e38,
    123456789.0,
    1e-9,
    7,
]


def _shipped() -> dict[str, str]:
    return {path.name: path.read_text(encoding='utf-8') for path in sorted(VEHICLES.glob('*.yaml'))}


def _paths(data: Any, prefix: tuple[Any, ...] = ()) -> Iterator[tuple[Any, ...]]:
    """Every path to a node of ``data`` (keys and list indices), the root excluded."""
    items = data.items() if isinstance(data, dict) else enumerate(data) if isinstance(data, list) else ()
    for key, value in items:
        yield prefix + (key,)
        yield from _paths(value, prefix + (key,))


def _parent(data: Any, path: tuple[Any, ...]) -> Any:
    for key in path[:-1]:
        data = data[key]
    return data


def _dump(data: Any) -> str:
    return yaml.safe_dump(data, sort_keys=False, allow_unicode=True, width=10**9)


# ----- mutations: each takes (rng, text, data) and returns the new file's text ------------
def set_odd_value(rng: random.Random, text: str, data: Any) -> str:
    path = rng.choice(list(_paths(data)))
    _parent(data, path)[path[-1]] = copy.deepcopy(rng.choice(ODD_VALUES))
    return _dump(data)


def scale_number(rng: random.Random, text: str, data: Any) -> str:
    numbers = [
        p
        for p in _paths(data)
        if isinstance(_parent(data, p)[p[-1]], (int, float)) and not isinstance(_parent(data, p)[p[-1]], bool)
    ]
    path = rng.choice(numbers)
    parent = _parent(data, path)
    parent[path[-1]] = parent[path[-1]] * 10.0 ** rng.randint(-30, 30) * rng.choice([1, -1])
    return _dump(data)


def delete_key(rng: random.Random, text: str, data: Any) -> str:
    path = rng.choice(list(_paths(data)))
    del _parent(data, path)[path[-1]]
    return _dump(data)


def add_key(rng: random.Random, text: str, data: Any) -> str:
    mappings = [()] + [p for p in _paths(data) if isinstance(_parent(data, p)[p[-1]], dict)]
    path = rng.choice(mappings)
    target = data if not path else _parent(data, path)[path[-1]]
    target[rng.choice(['extra', 'mass', 'r', 'psi', 'Position', 'k_lift\u00e9', 42])] = rng.choice(ODD_VALUES[:12])
    return _dump(data)


def duplicate_key(rng: random.Random, text: str, data: Any) -> str:
    lines = text.splitlines(keepends=True)
    keyed = [k for k, line in enumerate(lines) if ':' in line and not line.lstrip().startswith(('#', '-'))]
    k = rng.choice(keyed)
    return ''.join(lines[: k + 1] + [lines[k]] + lines[k + 1 :])


def deep_nesting(rng: random.Random, text: str, data: Any) -> str:
    depth = rng.choice([10, 70, 1000, 100_000])
    key = rng.choice(['name', 'gravity', 'modules', 'payload'])
    return text + f'\n{key}_nested: ' + '[' * depth + ']' * depth + '\n'


def deep_nesting_in_place(rng: random.Random, text: str, data: Any) -> str:
    depth = rng.choice([3, 65, 5000])
    return text.replace('mass: 1.5', 'mass: ' + '[' * depth + '1.5' + ']' * depth, 1)


def alias_bomb(rng: random.Random, text: str, data: Any) -> str:
    levels = rng.choice([3, 9, 12])
    lines = ['lol0: &l0 ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    lines += [f'lol{k}: &l{k} [' + ', '.join([f'*l{k - 1}'] * 9) + ']' for k in range(1, levels)]
    return text + '\n' + '\n'.join(lines) + '\n'


def alias_reuse(rng: random.Random, text: str, data: Any) -> str:
    """Valid YAML aliases: the module entries anchored and reused (duplicates coincide),
    or merged with an override (accepted)."""
    modules = data['modules']
    entry = json.dumps(modules[0])
    body = {'copy': '  - *m\n', 'merge': '  - {<<: *m, h: 0.9}\n', 'recursive': '  - &r [*r]\n'}
    kind = rng.choice(sorted(body))
    head = text.split('modules:')[0]
    return head + 'modules:\n' + f'  - &m {entry}\n' + body[kind]


def truncate(rng: random.Random, text: str, data: Any) -> str:
    return text[: rng.randrange(len(text))]


def binary_junk(rng: random.Random, text: str, data: Any) -> str:
    raw = text.encode('utf-8')
    at = rng.randrange(len(raw))
    junk = bytes(rng.randrange(256) for _ in range(rng.randint(1, 64)))
    return (raw[:at] + junk + raw[at:]).decode('latin-1')  # written back as bytes below


def unicode_noise(rng: random.Random, text: str, data: Any) -> str:
    at = rng.randrange(len(text))
    noise = rng.choice(['\ufeff', '\u2028', '\x00', '\u00e9', '\U0001f681', '\t', '\x1b[31m', '\u202e'])
    return text[:at] + noise + text[at:]


def many_modules(rng: random.Random, text: str, data: Any) -> str:
    count = rng.choice([2, 5, MAX_MODULES + 1, 5000])
    data['modules'] = [{'position': [0.5 * k, 0.0, 0.0], 'yaw': 0.0} for k in range(count)]
    return _dump(data)


def wrong_container(rng: random.Random, text: str, data: Any) -> str:
    key = rng.choice(['module', 'modules', 'payload', 'name'])
    data[key] = rng.choice([[data.get('module')], 'module', 3, {'0': data.get('modules')}, None])
    return _dump(data)


MUTATIONS: list[Callable[[random.Random, str, Any], str]] = [
    set_odd_value,
    set_odd_value,
    set_odd_value,
    scale_number,
    scale_number,
    delete_key,
    add_key,
    duplicate_key,
    deep_nesting,
    deep_nesting_in_place,
    alias_bomb,
    alias_reuse,
    truncate,
    binary_junk,
    unicode_noise,
    many_modules,
    wrong_container,
]


def mutated_files(directory: Path, count: int = N_MUTATIONS, seed: int = SEED) -> list[tuple[str, Path]]:
    """``count`` seeded mutations of the shipped files, written under ``directory``:
    (mutation name, path)."""
    rng = random.Random(seed)
    shipped = _shipped()
    files = []
    for k in range(count):
        name = rng.choice(sorted(shipped))
        text = shipped[name]
        mutation = rng.choice(MUTATIONS)
        result = mutation(rng, text, yaml.safe_load(text))
        path = directory / f'{k:03d}_{mutation.__name__}_{name}'
        path.write_bytes(result.encode('latin-1') if mutation is binary_junk else result.encode('utf-8'))
        files.append((mutation.__name__, path))
    return files


def _numbers(value: Any) -> Iterator[float]:
    if isinstance(value, dict):
        for item in value.values():
            yield from _numbers(item)
    elif isinstance(value, list):
        for item in value:
            yield from _numbers(item)
    elif isinstance(value, (int, float)) and not isinstance(value, bool):
        yield float(value)


def _reject_constant(token: str) -> float:
    raise ValueError(f'non-finite JSON token {token}')


def strict_json(text: str) -> Any:
    """JSON without NaN/Infinity tokens and with every number finite."""
    data = json.loads(text, parse_constant=_reject_constant)
    assert all(math.isfinite(x) for x in _numbers(data)), 'a number overflowed to infinity'
    return data


def test_loader_accepts_with_finite_figures_or_refuses_with_one_line(tmp_path: Path) -> None:
    outcomes: Counter[str] = Counter()
    by_mutation: Counter[tuple[str, str]] = Counter()
    for mutation, path in mutated_files(tmp_path):
        try:
            vehicle = load_vehicle(path)
        except ConfigError as exc:
            message = str(exc)
            assert '\n' not in message and message.startswith(f'{path}: '), message
            outcome = 'refused'
        else:
            assert vehicle.n_modules <= MAX_EXACT_SET_MODULES, 'the fuzz keeps accepted vehicles small'
            strict_json(json.dumps(full_report(vehicle, NO_DISTURBANCE), allow_nan=False))
            outcome = 'accepted'
        outcomes[outcome] += 1
        by_mutation[(mutation, outcome)] += 1
    print(f'\nloader, {N_MUTATIONS} mutations (seed {SEED}): {dict(outcomes)}')
    print('  ' + ', '.join(f'{m} {o}: {n}' for (m, o), n in sorted(by_mutation.items())))
    assert outcomes['accepted'] > 0 and outcomes['refused'] > 0
    assert sum(outcomes.values()) == N_MUTATIONS


def _analyze(path: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [str(EXECUTABLE), 'analyze', str(path), '--json'],
        capture_output=True,
        text=True,
        timeout=240,
        errors='backslashreplace',
    )


def assert_cli_outcome(path: Path, result: subprocess.CompletedProcess[str]) -> str:
    """'accepted' (exit 0, finite strict JSON) or 'refused' (exit 2, one stderr line
    naming the file); anything else fails."""
    assert 'Traceback' not in result.stderr, result.stderr[-2000:]
    if result.returncode == 0:
        strict_json(result.stdout)
        return 'accepted'
    assert result.returncode == 2, (result.returncode, result.stderr[-2000:])
    lines = result.stderr.splitlines()
    assert len(lines) == 1 and str(path) in lines[0], lines
    return 'refused'


def test_cli_accepts_with_finite_json_or_exits_2_with_one_line(tmp_path: Path) -> None:
    files = mutated_files(tmp_path)
    sample = random.Random(SEED + 1).sample(files, N_CLI_SAMPLES)
    # one accepted file for sure: a shipped vehicle with its aliases merged in
    sample.append(('shipped', VEHICLES / 'planar3.yaml'))
    with ThreadPoolExecutor(max_workers=2) as pool:
        results = list(pool.map(lambda item: _analyze(item[1]), sample))
    outcomes = Counter(assert_cli_outcome(path, result) for (_, path), result in zip(sample, results, strict=False))
    statuses = Counter(result.returncode for result in results)
    print(f'\nmodular-vtol analyze --json, {len(sample)} files: {dict(outcomes)}, exit statuses {dict(statuses)}')
    assert outcomes['accepted'] > 0 and outcomes['refused'] > 0


@pytest.mark.timeout(600)
def test_a_1000_module_ring_is_analysed_without_exact_sets(tmp_path: Path) -> None:
    """The 1000-module ring (r = 64 m: neighbours 2 r sin(pi / N) = 0.402 m apart, just
    clear of the 0.4 m modules) gets ranks, hover and limits, the set geometry skipped."""
    n, radius = MAX_MODULES, 64.0
    path = tmp_path / 'ring1000.yaml'
    generated = subprocess.run(
        [str(EXECUTABLE), 'generate', 'ring', '--modules', str(n), '--radius', str(radius), '-o', str(path)],
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert generated.returncode == 0, generated.stderr
    result = _analyze(path)
    assert assert_cli_outcome(path, result) == 'accepted'
    report = strict_json(result.stdout)
    assert report['n_modules'] == n
    assert (report['rank_fa'], report['rank_vt']) == (6, 4)  # any ring of >= 3 modules (Proposition 2)
    assert report['min_module_spacing'] == pytest.approx(2 * radius * math.sin(math.pi / n), rel=1e-9)
    assert report['modules_overlap'] is False
    assert report['exact_sets'] is False and report['force_set']['volume'] is None
    assert report['hover']['feasible'] is True and report['hover']['eq22_necessary_condition'] is True
    # vertical limit: all N thrusts at T_hov + T_bar (or down to T_hov - T_bar)
    thrust_range = 1.2
    assert report['max_disturbance_force']['+z'] == pytest.approx(n * thrust_range, rel=1e-6)
    assert report['force_set']['bounds'][1][2] == pytest.approx(
        -n * (report['hover_thrust_per_module'] - thrust_range), rel=1e-9
    )

    too_many = subprocess.run(
        [
            str(EXECUTABLE),
            'generate',
            'ring',
            '--modules',
            str(n + 1),
            '--radius',
            '70',
            '-o',
            str(tmp_path / 'ring1001.yaml'),
        ],
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert too_many.returncode == 2 and len(too_many.stderr.splitlines()) == 1
    assert f'1 to {n} modules, got {n + 1}' in too_many.stderr
