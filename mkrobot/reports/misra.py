"""MISRA C:2012 and cppcheck findings on C files, by Debian's cppcheck.

``cppcheck --addon=misra`` checks the MISRA C:2012 rules it implements; cppcheck ships no
rule texts (they are the standard's, under copyright), so each finding is named by its rule
number and classified by the standard's category, kept here as data (:data:`CATEGORIES`).
``cppcheck --enable=all --std=c99`` is run separately (its own checks: style, portability,
performance, warnings) on the generated sources together with a program that calls every API
function (the fuzz harness, ``tests/c/fuzz_api.c``): its ``unusedFunction`` check is a
whole-program analysis, meaningless for a library checked alone; only the findings in the
generated files are reported.
"""
from __future__ import annotations

import shutil
import subprocess
from collections import Counter
from dataclasses import asdict, dataclass
from pathlib import Path

from mkrobot.emission.capi import HEADER, SOURCES


def _rules(category: str, spec: str) -> dict[str, str]:
    """``"1.1 1.3 2.1-2"`` -> {"1.1": category, "1.3": ..., "2.1": ..., "2.2": ...}."""
    rules = {}
    for item in spec.split():
        section, numbers = item.split(".")
        first, _, last = numbers.partition("-")
        for n in range(int(first), int(last or first) + 1):
            rules[f"{section}.{n}"] = category
    return rules


#: The category of every MISRA C:2012 rule and directive (MISRA C:2012 third edition with
#: Amendments 1 and 2, Appendix A "Summary of guidelines"): mandatory rules admit no
#: deviation, required ones a formal deviation, advisory ones a recorded one.
CATEGORIES: dict[str, str] = {
    **_rules("mandatory", "9.1 12.5 13.6 17.3-4 17.6 19.1 21.13 21.17-20 22.2 22.4-6"),
    **_rules("required", "1.1 1.3-4 2.1-2 3.1-2 4.1 5.1-8 6.1-2 7.1-4 8.1-6 8.8 8.10 8.12 "
                         "8.14 9.2-5 10.1-4 10.6-8 11.1-3 11.6-9 12.2 13.1-2 13.5 14.1-4 15.2-3 "
                         "15.6-7 16.1-7 17.1-2 17.7 18.1-3 18.6-8 20.2-4 20.6-9 20.11-14 "
                         "21.1-11 21.14-16 21.21 22.1 22.3 22.7-10"),
    **_rules("advisory", "1.2 2.3-7 4.2 5.9 8.7 8.9 8.11 8.13 10.5 11.4-5 12.1 12.3-4 13.3-4 "
                         "15.1 15.4-5 17.5 17.8 18.4-5 19.2 20.1 20.5 20.10 21.12"),
    **{f"Dir {k}": v for k, v in {**_rules("required", "1.1 2.1 3.1 4.1 4.3 4.7 4.10-12 4.14"),
                                  **_rules("advisory", "4.2 4.4-6 4.8-9 4.13")}.items()},
}
ORDER = ("mandatory", "required", "advisory", "unclassified")
#: A program that calls every API function (present in a clone of the repository).
#: The programs that call the API (the fuzz harnesses of the paper's laws and of the extended
#: law): the whole program of the ``--enable=all`` run.
CALLERS = tuple(Path(__file__).resolve().parents[2] / "tests" / "c" / name
                for name in ("fuzz_api.c", "fuzz_api_ext.c", "fuzz_api_est.c"))
#: cppcheck messages about its own configuration, not about the code.
CONFIGURATION = ("missingIncludeSystem", "missingInclude", "checkersReport")


@dataclass(frozen=True)
class Finding:
    """One finding: ``tool`` is ``"misra"`` (rule = MISRA rule number, category from
    :data:`CATEGORIES`) or ``"cppcheck"`` (rule = cppcheck's id, category = its severity)."""

    tool: str
    file: str
    line: int
    rule: str
    category: str
    message: str


class CppcheckMissing(RuntimeError):
    """cppcheck is not installed."""


def category(rule: str) -> str:
    """The MISRA C:2012 category of a rule or directive number ("10.6", "Dir 4.1")."""
    return CATEGORIES.get(rule, "unclassified")


_TEMPLATE = "{file}\t{line}\t{severity}\t{id}\t{message}"


def _run(args: list[str]) -> list[list[str]]:
    if shutil.which("cppcheck") is None:
        raise CppcheckMissing("cppcheck not installed (apt-get install cppcheck)")
    proc = subprocess.run(["cppcheck", "-q", f"--template={_TEMPLATE}", *args],
                          capture_output=True, text=True, timeout=600)
    if proc.returncode != 0:
        raise RuntimeError(f"cppcheck failed: {proc.stderr.strip()}")
    return [line.split("\t", 4) for line in proc.stderr.splitlines() if line.count("\t") >= 4]


def misra_findings(files: list[Path], include_dirs: tuple[Path, ...] = ()) -> list[Finding]:
    """``cppcheck --addon=misra --std=c99`` on ``files``, classified by MISRA category."""
    result = []
    for path, line, _, rule_id, message in _run(
            ["--addon=misra", "--std=c99", *[f"-I{d}" for d in include_dirs],
             *map(str, files)]):
        if not rule_id.startswith("misra-c2012-"):
            continue
        rule = rule_id.removeprefix("misra-c2012-")
        rule = f"Dir {rule.removeprefix('dir-')}" if rule.startswith("dir-") else rule
        result.append(Finding("misra", path, int(line), rule, category(rule), message))
    return result


def cppcheck_findings(files: list[Path], include_dirs: tuple[Path, ...] = ()) -> list[Finding]:
    """``cppcheck --enable=all --std=c99`` on ``files`` (configuration notes left out)."""
    return [Finding("cppcheck", path, int(line), rule_id, severity, message)
            for path, line, severity, rule_id, message in _run(
                ["--enable=all", "--std=c99", *[f"-I{d}" for d in include_dirs],
                 *map(str, files)])
            if rule_id not in CONFIGURATION]


def summary(findings: list[Finding]) -> dict[str, dict[str, dict[str, int]]]:
    """``{file name: {category: {rule: count}}}``."""
    result: dict[str, dict[str, Counter]] = {}
    for f in findings:
        result.setdefault(Path(f.file).name, {}).setdefault(f.category, Counter())[f.rule] += 1
    return {file: {c: dict(sorted(rules.items())) for c, rules in cats.items()}
            for file, cats in sorted(result.items())}


def report(generated: Path, callers: tuple[Path, ...] | None = CALLERS) -> dict:
    """Both checks on the generated sources (the header comes in through them); the
    ``--enable=all`` run includes ``callers`` (those that exist) as the whole program."""
    files = [Path(generated) / s for s in SOURCES]
    program = [Path(c) for c in (callers or ()) if Path(c).is_file()]
    try:
        misra = misra_findings(files, (Path(generated),))
        other = [f for f in cppcheck_findings(files + program, (Path(generated),))
                 if Path(f.file).resolve() in {p.resolve() for p in files}
                 or Path(f.file).name == HEADER]
    except CppcheckMissing as err:
        return {"skipped": str(err)}
    version = subprocess.run(["cppcheck", "--version"], capture_output=True, text=True).stdout
    return {"cppcheck": version.strip(), "header": HEADER,
            "caller": ", ".join(str(p) for p in program) if program else None,
            "misra": summary(misra), "enable_all": summary(other),
            "findings": [asdict(f) for f in misra + other]}


def format_report(result: dict) -> list[str]:
    """Lines of the findings tables (per file and category, rule x count)."""
    if "skipped" in result:
        return [f"MISRA C:2012 / cppcheck: skipped ({result['skipped']})"]
    lines = [f"MISRA C:2012 findings ({result['cppcheck']} --addon=misra --std=c99), "
             "per file and category:"]
    for title, table in (("misra", result["misra"]), ("enable_all", result["enable_all"])):
        if title == "enable_all":
            lines.append("cppcheck --enable=all --std=c99, per file and severity:")
        if not table:
            lines.append("  none")
        for file, cats in table.items():
            for cat in sorted(cats, key=lambda c: ORDER.index(c) if c in ORDER else len(ORDER)):
                rules = ", ".join(f"{r} x{n}" for r, n in cats[cat].items())
                lines.append(f"  {file:<22}{cat:<13}{rules}")
    return lines
