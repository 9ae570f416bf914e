"""How the URLB tools name the methods in tables and figures (`tools/urlb_report.py`, `tools/urlb_costs.py`,
`tools/urlb_mmd_outcome.py`).

A method is an exp_name, with " (label)" after it when `tools/urlb_report.py --labels` labels its folder. Every
exp_name starting with FOCUS is a HUSD setting, named by its HusdSetting: the mmd_lambda and the MMD estimator of
its runs' config.json ("HUSD (λ=1000)"; the estimator is named only where it is not the paper's:
"HUSD (λ=1000, HSIC)"; a setting whose runs take each domain's own lambda lists them: "HUSD (λ: walker 1000,
quadruped 100)"). The settings of a report are passed to `display` as a read-only mapping (husd_settings in
tools/urlb_report.py builds it from the runs), so that a name depends on the runs given and on nothing else.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass

DISPLAY_NAMES = {"husd_ddpg": "HUSD", "cic_ddpg": "CIC", "apt_ddpg": "APT", "becl_ddpg": "BeCL", "moss_ddpg": "MOSS",
                 "ddpg": "DDPG, no pretraining"}
"""exp_name -> the name in tables and figures (in this order where methods are listed by name)"""
FOCUS, CONTROL = "husd_ddpg", "ddpg"
"""the comparisons: every HUSD setting (an exp_name starting with FOCUS) against every other method, every other
method against CONTROL"""
PAPER_ESTIMATOR = "incomplete"
"""husd_ddpg.py --mmd-estimator of the paper, and of every config.json without `mmd_estimator` (it predates the
flag)"""
ESTIMATOR_NAMES = {"hsic": "HSIC"}
"""--mmd-estimator -> its name beside a HUSD setting's lambda (the paper's estimator is not named)"""


@dataclass(frozen=True)
class HusdSetting:
    """What names a HUSD setting: the mmd_lambda and the --mmd-estimator of its runs; `per_domain`, ((domain,
    lambda), ...) in urlb_env.DOMAINS order, where its runs take one lambda a domain and not the same one on every
    domain (mmd_lambda is then NaN)."""
    mmd_lambda: float
    estimator: str = PAPER_ESTIMATOR
    per_domain: tuple[tuple[str, float], ...] = ()

    def lambdas(self) -> float | dict[str, float]:
        """The lambda, or {domain: lambda} for a per-domain setting (comparisons.json's husd_lambdas)."""
        return dict(self.per_domain) if self.per_domain else self.mmd_lambda


HusdSettings = Mapping[str, HusdSetting]
"""method -> its HusdSetting, for the HUSD settings of one report (read-only)"""


def is_husd(method: str) -> bool:
    """A HUSD setting: an exp_name starting with FOCUS (husd_ddpg, husd_ddpg_lam1000, ...)."""
    return method.partition(" (")[0].startswith(FOCUS)


def setting_name(mmd_lambda: float, estimator: str = PAPER_ESTIMATOR, exp_name: str = "",
                 per_domain: tuple[tuple[str, float], ...] = ()) -> str:
    """A HUSD setting's name: "HUSD (λ=1000)", the estimator beside the lambda where it is not the paper's
    ("HUSD (λ=1000, HSIC)"), and `exp_name` last where one is given ("HUSD (λ=15, husd_ddpg_lam15)"); with
    `per_domain`, each domain's lambda ("HUSD (λ: walker 1000, quadruped 100)")."""
    parts = [("λ: " + ", ".join(f"{d} {lam:g}" for d, lam in per_domain)) if per_domain else f"λ={mmd_lambda:g}"]
    if estimator != PAPER_ESTIMATOR:
        parts.append(ESTIMATOR_NAMES.get(estimator, estimator))
    if exp_name:
        parts.append(exp_name)
    return f"{DISPLAY_NAMES[FOCUS]} ({', '.join(parts)})"


def display(method: str, settings: HusdSettings) -> str:
    """A method's name in tables and figures: DISPLAY_NAMES of its exp_name, a HUSD setting named by its setting
    (`settings`, setting_name), its --labels label kept. A suffixed setting with the setting of another one
    (husd_ddpg_lam15 beside husd_ddpg, both at 15 with one estimator) is named by its exp_name too, so that no two
    rows share a name."""
    name, sep, label = method.partition(" (")
    if method in settings:
        mine = settings[method]
        twin = any(m != method and m.partition(" (")[2] == label and s == mine and m.partition(" (")[0] < name
                   for m, s in settings.items())
        shown = setting_name(mine.mmd_lambda, mine.estimator, name if twin else "", mine.per_domain)
    else:
        shown = DISPLAY_NAMES.get(name, name)
    return shown + (f" ({label}" if sep else "")


def by_name(methods: Iterable[str]) -> list[str]:
    """Methods in DISPLAY_NAMES order (others after them, alphabetically; the HUSD settings first, husd_ddpg
    before the suffixed ones), a label's methods together."""
    known = list(DISPLAY_NAMES)

    def key(m: str):
        name, _, label = m.partition(" (")
        rank = 0 if is_husd(m) else known.index(name) if name in known else len(known)
        return (label, rank, name != FOCUS, name)

    return sorted(methods, key=key)
