"""Command-line overrides checked before Hydra runs: a mistyped key gets the nearest real one.

Hydra refuses ``data.batchsize=3`` ("Key 'batchsize' is not in struct") without saying what was
meant, and ``data=linemd`` with a list of options. :func:`check_overrides` composes the config
with the command line's group choices only (``data=linemod``, ``+experiment=demo``, the first of
a sweep's options and each other one in turn), then looks up every plain ``key=value`` override
in it and names the nearest existing key (:func:`difflib.get_close_matches`) of an unknown one.

The value of each such override is then checked against the type of the key's default
(:func:`check_value_type`): ``data.batch_size=10.5`` is refused here, naming the key and its
default, rather than inside torch after the sets have rendered.

Left alone, for Hydra to handle: additions (``+new.key=1``, ``++key=1``), deletions (``~key``),
``hydra.*`` / ``hydra/...`` overrides, flags such as ``-m`` and ``--cfg job``, and anything
Hydra itself refuses to parse or compose (it reports those better than a guess would).
"""
from __future__ import annotations

import difflib
from collections.abc import Iterator, Sequence

from omegaconf import OmegaConf

from tripose.conf import CONF_DIR
from tripose.run.config import ConfigError


def check_overrides(
    args: Sequence[str], config_name: str = "train", base: Sequence[str] = (), also: Sequence[str] = ()
) -> None:
    """Raises on a command-line override of a config key or group option that does not exist, or
    of a value of another type than the key's default (:func:`check_value_type`).

    Args:
        args: the command line after the program, e.g. ``sys.argv[1:]`` of ``python -m
            tripose.train`` (Hydra flags such as ``-m`` and ``--cfg job`` may be among them).
        config_name: the primary config in ``conf/`` (``--config-name`` on the line wins).
        base: overrides composed beneath ``args`` but not checked (a trained run's own
            overrides when ``tripose.evaluate`` composes it again).
        also: names the command accepts besides config keys (``run_dir``, ``ckpt``), offered
            as suggestions only.

    Raises:
        ConfigError: e.g. ``unknown config key 'data.batchsize' (did you mean 'data.batch_size'?)``,
            ``data.batch_size must be an integer (default 100), got 10.5``.
    """
    from hydra._internal.utils import get_args_parser
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from hydra.errors import HydraException

    if "--version" in args:
        return
    try:
        ns = get_args_parser().parse_args(list(args))
    except SystemExit:  # a malformed flag: Hydra prints its usage message
        return
    if ns.help or ns.hydra_help or ns.info or ns.shell_completion or ns.experimental_rerun:
        return  # no job runs
    if ns.config_path or ns.config_dir:
        return  # another config search path than conf/: nothing to check against
    config_name = ns.config_name or config_name
    parser = OverridesParser.create()
    try:
        mine = parser.parse_overrides(list(ns.overrides))
        below = parser.parse_overrides(list(base))
    except HydraException:
        return  # a syntax error: Hydra names it
    if base:
        lines = merge_overrides(list(base), [o.input_line for o in mine])
        everything = parser.parse_overrides(lines)
    else:
        everything = below + mine

    # Group choices, each with its options (a sweep has several), checked against conf/<group>/.
    choices: list[tuple[str, list[str]]] = []
    for o in everything:
        if o.is_hydra_override() or o.is_delete() or not _is_group(o.key_or_group):
            continue
        options = _options(o)
        if o in mine:
            _check_options(o.key_or_group, options)
        prefix = "+" if o.is_add() else "++" if o.is_force_add() else ""
        group = o.key_or_group + (f"@{o.package}" if o.package else "")
        choices.append((f"{prefix}{group}", options))

    defaults: dict[str, object] = {}
    for variant in _variants(choices):
        try:
            # A key under several options keeps the first option's default (the one run first).
            defaults = {**_composed_defaults(config_name, variant), **defaults}
        except HydraException:
            return  # Hydra reports a composition error itself, with its context
    keys = set(defaults)
    for o in mine:
        if o.is_add() or o.is_force_add():
            parts = o.key_or_group.split(".")
            keys |= {".".join(parts[: i + 1]) for i in range(len(parts))}
    for o in mine:
        if o.is_hydra_override() or o.is_delete() or o.is_add() or o.is_force_add() or _is_group(o.key_or_group):
            continue
        key = o.key_or_group
        if key not in keys:
            near = difflib.get_close_matches(key, sorted(keys | set(also)), n=1, cutoff=0.6)
            hint = f"did you mean {near[0]!r}?" if near else f"to add a new key, write +{key}=..."
            raise ConfigError(f"unknown config key {key!r} ({hint})")
        for value in _values(o):
            check_value_type(key, value, defaults.get(key))  # a key added by +key=... has none


def expand_home(argv: list[str]) -> list[str]:
    """``key=~/folder`` arguments with the home folder written out, in place (and returned).

    A shell expands ``~`` only at a word's start or in a variable assignment, and
    ``data.root=~/cad`` is neither, so it reaches Hydra as typed, whose lexer refuses ``~`` there.
    Values ``~`` and ``~/...`` (or ``~user/...``) are expanded; ``~key`` (Hydra's deletion) and
    a ``~`` inside a value are left as they are.
    """
    import os

    for i, a in enumerate(argv):
        key, eq, value = a.partition("=")
        if eq and key and not key.startswith("~") and (value == "~" or value.startswith("~")):
            expanded = os.path.expanduser(value)
            if expanded != value:
                argv[i] = f"{key}={expanded}"
    return argv


def exit_on_bad_overrides(args: Sequence[str], prog: str, config_name: str = "train", **kwargs) -> None:
    """:func:`check_overrides` for an entry point's ``__main__``: one line on stderr, exit status 1."""
    try:
        check_overrides(args, config_name, **kwargs)
    except ConfigError as e:
        raise SystemExit(f"{prog}: {e}") from None


def _is_group(name: str) -> bool:
    # A config group is a folder of conf/ ("data", "noise"); a dotted name is a key.
    return "." not in name and (CONF_DIR / name).is_dir()


def _group_options(group: str) -> list[str]:
    return sorted(p.stem for p in (CONF_DIR / group).glob("*.yaml"))


def _options(o) -> list[str]:
    """The option names a group override picks: one, or a sweep's (``loss=static,dynamic``, ``glob(*)``)."""
    from hydra.core.override_parser.types import Glob

    v = o.value()
    if isinstance(v, Glob):
        return v.filter(_group_options(o.key_or_group))
    if o.is_sweep_override():
        return list(o.sweep_string_iterator())
    return [str(v)]


def _check_options(group: str, options: list[str]) -> None:
    known = _group_options(group)
    for opt in options:
        if opt not in known and opt != "null":
            near = difflib.get_close_matches(opt, known, n=1, cutoff=0.5)
            hint = f"did you mean {near[0]!r}? " if near else ""
            raise ConfigError(f"unknown option {opt!r} for config group {group!r} ({hint}options: {', '.join(known)})")


def _variants(choices: list[tuple[str, list[str]]]) -> Iterator[list[str]]:
    """Override lists to compose: every group at its first option, then each sweep's other
    options one at a time (a key may exist under one option only; all combinations would
    multiply)."""
    first = [f"{g}={opts[0]}" for g, opts in choices if opts]
    yield first
    for i, (g, opts) in enumerate(choices):
        for opt in opts[1:]:
            yield [*first[:i], f"{g}={opt}", *first[i + 1:]]


#: Keys whose default is an integer but which take a string too: ``render_workers: auto`` (one
#: process per core; the presets that pin it write 2) and Lightning's ``trainer.devices`` (``auto``,
#: ``"0,1"`` or a list of device ids). Their values are checked later: :func:`tripose.run.config.validate`
#: and Lightning.
NOT_TYPE_CHECKED = ("render_workers", "trainer.devices")


def _values(o) -> list:
    """The values a ``key=value`` override gives: one, or each option of a sweep (``10,20``,
    ``range(0,3)``); none for what Hydra's sweepers draw themselves (``interval(0,1)``)."""
    from hydra.core.override_parser.types import IntervalSweep

    v = o.value()
    if isinstance(v, IntervalSweep):
        return []
    return list(o.sweep_iterator()) if o.is_sweep_override() else [v]


def _show(value: object) -> str:
    """A value as it would be written on the command line: ``10.5``, ``true``, ``'two'``, ``[1, 2]``."""
    if isinstance(value, bool):
        return "true" if value else "false"
    return repr(value) if isinstance(value, str) else str(value)


def check_value_type(key: str, value: object, default: object) -> None:
    """Refuses a command-line ``value`` of another type than ``key``'s ``default``: an integer
    key takes integers only (not ``10.5``, nor ``10.0``: write ``10``), a float key integers or
    floats, a boolean key ``true``/``false``; none of them a string or a list. ``null`` passes
    anywhere (the config's own checks decide), and so does anything for a key whose default is a
    string, a list, a mapping, null or an interpolation, or which is in :data:`NOT_TYPE_CHECKED`.

    Raises:
        ConfigError: e.g. ``data.batch_size must be an integer (default 100), got 10.5``.
    """
    if value is None or key in NOT_TYPE_CHECKED or (isinstance(value, str) and value.startswith("${")):
        return  # null, or an interpolation of another key (resolved, and checked, later)
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ConfigError(f"{key} must be true or false (default {_show(default)}), got {_show(value)}")
    elif isinstance(default, int):
        if isinstance(value, int) and not isinstance(value, bool):
            return
        whole = isinstance(value, float) and value.is_integer()
        hint = f": write {int(value)}" if whole else ""
        raise ConfigError(f"{key} must be an integer (default {default}), got {_show(value)}{hint}")
    elif isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{key} must be a number (default {default:g}), got {_show(value)}")


def _composed_defaults(config_name: str, overrides: list[str]) -> dict[str, object]:
    """Every dotted key of the composed config (without ``hydra``) and its value, unresolved
    (an interpolation stays its ``${...}`` string; a list or a mapping is its container)."""
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    GlobalHydra.instance().clear()
    try:
        with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
            cfg = compose(config_name=config_name, overrides=overrides)
    finally:
        GlobalHydra.instance().clear()
    out: dict[str, object] = {}

    def walk(node, prefix: str) -> None:
        items = node.items() if isinstance(node, dict) else enumerate(node) if isinstance(node, list) else ()
        for k, v in items:
            key = f"{prefix}{k}"
            out[key] = v
            walk(v, key + ".")

    walk(OmegaConf.to_container(cfg, resolve=False), "")
    return out


def override_key(override: str) -> str:
    """The key (or group) an override sets: ``+data.x=1`` -> ``data.x``."""
    return override.split("=", 1)[0].lstrip("+~")


def merge_overrides(old: list[str], new: list[str]) -> list[str]:
    """``old`` overrides with ``new`` on top: a new ``k=v`` replaces the old ``k``; a new group
    choice (``data=linemod``) also drops the old keys inside that group (``data.root=...``)."""
    new_keys = {override_key(o) for o in new}
    kept = []
    for o in old:
        k = override_key(o)
        if k in new_keys or any(k.startswith(n + ".") for n in new_keys):
            continue
        kept.append(o)
    return kept + list(new)
