"""MISRA C:2012 tooling: cppcheck's findings parsed and classified by the standard's category."""
import shutil

import pytest

from mkrobot.reports import misra

pytestmark = pytest.mark.skipif(shutil.which("cppcheck") is None,
                                reason="cppcheck not installed (apt-get install cppcheck)")

PLANTED = """#include <stddef.h>
int positive(const int *p);
int positive(const int *p)
{
  int result = 0;
  if (p) {
    result = (*p > 0) ? 1 : 0;
  }
  return result;
}
"""


def test_categories_follow_the_standard():
    assert misra.category("9.1") == "mandatory"
    assert misra.category("10.6") == "required"
    assert misra.category("14.4") == "required"
    assert misra.category("15.5") == "advisory"
    assert misra.category("Dir 4.1") == "required"
    assert misra.category("99.9") == "unclassified"
    assert set(misra.CATEGORIES.values()) == {"mandatory", "required", "advisory"}


def test_planted_violation_is_found_and_classified(tmp_path):
    bad = tmp_path / "bad.c"
    bad.write_text(PLANTED)
    found = {(f.rule, f.category) for f in misra.misra_findings([bad])}
    assert ("14.4", "required") in found  # `if (p)`: a pointer is not essentially Boolean
    good = tmp_path / "good.c"
    good.write_text(PLANTED.replace("if (p)", "if (p != NULL)"))
    assert "14.4" not in {f.rule for f in misra.misra_findings([good])}


def test_enable_all_finds_a_planted_bug(tmp_path):
    bad = tmp_path / "bug.c"
    bad.write_text("int f(void);\nint f(void)\n{\n  int x;\n  return x;\n}\n")
    findings = misra.cppcheck_findings([bad])
    assert any(f.rule in ("uninitvar", "legacyUninitvar") for f in findings), findings
    summary = misra.summary(findings)
    assert "bug.c" in summary


@pytest.mark.slow
def test_report_of_generated_lists_each_file(tmp_path):
    from mkrobot.runtime.compiled import DEFAULT_GENERATED

    result = misra.report(DEFAULT_GENERATED)
    lines = misra.format_report(result)
    assert lines[0].startswith("MISRA C:2012")
    assert all(f["category"] in misra.ORDER or f["tool"] == "cppcheck" for f in result["findings"])


def test_emitted_sincos_has_no_mandatory_or_required_finding(tmp_path):
    from codegen.sincos import sincos_source

    source = tmp_path / "sincos.c"
    source.write_text("#include <stdint.h>\nvoid mk_sincosf(float x, float *s, float *c);\n"
                      + sincos_source(static=False))
    findings = misra.misra_findings([source])
    assert findings, "expected the advisory union (19.2) at least"
    assert {f.category for f in findings} <= {"advisory"}, misra.summary(findings)


@pytest.fixture(scope="module")
def generated_report():
    from mkrobot.runtime.compiled import DEFAULT_GENERATED

    return misra.report(DEFAULT_GENERATED)


@pytest.mark.slow
def test_generated_has_no_mandatory_or_required_finding(generated_report):
    """MISRA C:2012 in CI: zero findings of mandatory and required rules in generated/."""
    bad = [f for f in generated_report["findings"]
           if f["tool"] == "misra" and f["category"] in ("mandatory", "required", "unclassified")]
    assert bad == [], bad


def test_every_advisory_finding_has_a_deviation_record(generated_report):
    """Each advisory rule still reported is listed in docs/firmware.md's deviation record."""
    from pathlib import Path
    import re

    doc = (Path(__file__).resolve().parent.parent / "docs" / "firmware.md").read_text()
    record = doc[doc.index("## MISRA C:2012 deviation record"):]
    listed = set(re.findall(r"^\| (\d+\.\d+) \| advisory \|", record, re.MULTILINE))
    reported = {f["rule"] for f in generated_report["findings"]
                if f["tool"] == "misra" and f["category"] == "advisory"}
    assert reported <= listed, reported - listed


def test_generated_is_clean_under_enable_all(generated_report):
    """cppcheck --enable=all, with the fuzz harness as the program that calls the API."""
    assert generated_report["caller"] is not None
    assert generated_report["enable_all"] == {}, generated_report["enable_all"]


@pytest.mark.slow
def test_enable_all_needs_the_whole_program():
    """The control for the test above: the library checked alone has its API functions
    reported unused (a whole-program check), so the caller is what silences them."""
    from mkrobot.runtime.compiled import DEFAULT_GENERATED

    alone = misra.report(DEFAULT_GENERATED, callers=None)
    rules = {rule for cats in alone["enable_all"].values() for r in cats.values() for rule in r}
    assert rules == {"unusedFunction"}


@pytest.fixture(scope="module")
def body_point_report():
    """The C of the rigid robot's default output (the body point), its fuzz harness as the
    program that calls it."""
    from pathlib import Path

    from mkrobot.model.mechanics import DerivedModel, load_robot
    from mkrobot.outputs.design import default_design
    from mkrobot.runtime.compiled import generated_for

    root = Path(__file__).resolve().parent.parent
    model = DerivedModel(load_robot(root / "examples" / "robots" / "paper.toml"))
    folder = generated_for(model, default_design(model).output)
    return misra.report(folder, callers=(root / "tests" / "c" / "fuzz_state.c",
                                         root / "tests" / "c" / "fuzz_api_ext.c",
                                         root / "tests" / "c" / "fuzz_api_est.c"))


def test_body_point_has_no_mandatory_or_required_finding(body_point_report):
    if "skipped" in body_point_report:
        pytest.skip(body_point_report["skipped"])
    bad = [f for f in body_point_report["findings"]
           if f["tool"] == "misra" and f["category"] in ("mandatory", "required", "unclassified")]
    assert bad == [], bad


def test_body_point_advisory_findings_are_recorded(body_point_report):
    from pathlib import Path
    import re

    if "skipped" in body_point_report:
        pytest.skip(body_point_report["skipped"])
    doc = (Path(__file__).resolve().parent.parent / "docs" / "firmware.md").read_text()
    record = doc[doc.index("## MISRA C:2012 deviation record"):]
    listed = set(re.findall(r"^\| (\d+\.\d+) \| advisory \|", record, re.MULTILINE))
    reported = {f["rule"] for f in body_point_report["findings"]
                if f["tool"] == "misra" and f["category"] == "advisory"}
    assert reported <= listed, reported - listed
    assert body_point_report["enable_all"] == {}, body_point_report["enable_all"]
