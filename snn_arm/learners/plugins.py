"""Learners by name, from the entry-point group ``snn_arm.learners``: snn-arm's own learners and
those of any installed package (docs/learners.md, "Writing a learner").

A package declares one in its pyproject.toml::

    [project.entry-points."snn_arm.learners"]
    my_rule = "my_package.rules:MyRule"

and a spec names it like a built-in (``learner = "my_rule"``). Only an installed package's
metadata says what a name loads: nothing is ever imported from a path written in a data file.
"""

from __future__ import annotations

import dataclasses
import importlib.metadata

from snn_arm.learners import params as P

GROUP = "snn_arm.learners"
HOME = "snn-arm"  # the distribution whose entry points are the built-in learners
THESIS = ("cma_es", "reinforce", "vf_local", "vf_global")  # listed first, in thesis 4.2's order
# What every learner class has (docs/learners.md, "The contract"); ``weights`` and ``network`` are
# checked on an instance, they may be set by the constructor.
METHODS = ("create", "act", "observe", "state", "restore")
# The learner of a method recorded from an agent outside snn-arm (snn_arm.gym.Recorder, snn_arm.spec):
# a name no plug-in may take.
EXTERNAL = "external"

# The leaderboard's families (docs/leaderboard.md, "Families"), by learner name: the spiking network's
# reward-modulated rules (thesis 4.2 and the delayed-reward rules beyond it), the black-box search over its
# weights, and the deep-RL baselines (Stable-Baselines3's, snn_arm.learners.deep). Any other learner,
# a plug-in or an agent recorded by snn_arm.gym.Recorder (EXTERNAL), is in OTHER.
FAMILIES = {
    "SNN rules": ("vf_local", "vf_global", "vf_global_explore", "vf_global_novelty", "reinforce", "actor_critic",
                  "reinforce_mc"),
    "black box": ("cma_es",),
    "deep RL": ("ppo", "a2c"),
}
OTHER = "plug-in / external"


def family(learner: str) -> str:
    """The family of the learner named ``learner`` (a key of FAMILIES, else OTHER)."""
    return next((name for name, members in FAMILIES.items() if learner in members), OTHER)


@dataclasses.dataclass(frozen=True)
class Entry:
    name: str
    value: str            # "module:Class"
    package: str          # the distribution declaring it
    version: str
    others: tuple = ()    # other distributions declaring the same name

    @property
    def origin(self) -> str:
        return f"{self.package} {self.version}"


def _normal(name: str) -> str:
    return name.lower().replace("_", "-").replace(".", "-")


def entries() -> dict[str, Entry]:
    """Every declared learner by name: snn-arm's first (the thesis's in its order, then the others),
    then the other packages' by package; ValueError when snn-arm's own metadata declares none."""
    def order(ep):
        package = "" if ep.dist is None else _normal(ep.dist.name)
        return package != HOME, THESIS.index(ep.name) if ep.name in THESIS else len(THESIS), package, ep.name

    found: dict[str, Entry] = {}
    for ep in sorted(importlib.metadata.entry_points(group=GROUP), key=order):
        package, version = (ep.dist.name, ep.dist.version) if ep.dist is not None else ("an unknown package", "")
        if ep.name in found:
            first = found[ep.name]
            found[ep.name] = dataclasses.replace(first, others=first.others + (package,))
        else:
            found[ep.name] = Entry(ep.name, ep.value, package, version)
    if not any(_normal(e.package) == HOME for e in found.values()):
        raise ValueError(f"snn-arm's package metadata declares no learners (entry-point group {GROUP}): snn-arm is "
                         "not installed, or was installed before its learners were declared; (re)install it with "
                         "pip install -e <the snn-arm folder>")
    return found


def check_class(cls, where: str):
    """``cls`` if it has what the runner calls and a well-formed ``PARAMS``, else ValueError naming ``where``."""
    missing = [name for name in (*METHODS, "PARAMS") if not hasattr(cls, name)]
    if missing:
        raise ValueError(f"{where} has no {', '.join(missing)}; a learner needs {', '.join(METHODS)} and PARAMS "
                         "(docs/learners.md)")
    not_callable = [name for name in METHODS if not callable(getattr(cls, name))]
    if not_callable:
        raise ValueError(f"{where}: {', '.join(not_callable)} must be callable")
    params = cls.PARAMS
    if not isinstance(params, dict):
        raise ValueError(f"{where}: PARAMS must be a dict of names to snn_arm.learners.Param, got "
                         f"{type(params).__name__}")
    for key, param in params.items():
        if not isinstance(key, str) or not key.isidentifier():
            raise ValueError(f"{where}: PARAMS key {key!r} is not a name (letters, digits, _)")
        if not isinstance(param, P.Param):
            raise ValueError(f"{where}: PARAMS[{key!r}] must be a snn_arm.learners.Param(default, check, help), got "
                             f"{type(param).__name__}")
        if not callable(param.check) or not isinstance(param.help, str):
            raise ValueError(f"{where}: PARAMS[{key!r}] needs a callable check(value, field) and a help string")
    return cls


def load(entry: Entry):
    """The learner class an entry point names, checked; ValueError naming the plug-in if it cannot be
    imported or breaks the contract."""
    where = f"learner {entry.name!r} ({entry.origin})"
    if entry.name == EXTERNAL:
        raise ValueError(f"{where}: the name {EXTERNAL!r} is reserved for agents recorded by snn_arm.gym.Recorder; "
                         "rename the entry point")
    if entry.others:
        raise ValueError(f"learner {entry.name!r} is declared by {entry.package} and by {', '.join(entry.others)}; "
                         "uninstall one of them")
    try:
        cls = importlib.metadata.EntryPoint(entry.name, entry.value, GROUP).load()
    except Exception as error:  # noqa: BLE001 - whatever a plug-in's import raises: one line naming it
        raise ValueError(f"{where}: cannot load {entry.value}: {type(error).__name__}: {error}") from error
    return check_class(cls, where)
