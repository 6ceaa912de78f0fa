import json

from activehof.cli import main
from activehof.cli.demo_cmd import own_rule_view


def test_demo_runs_with_the_shipped_model(tmp_path, capsys):
    assert main(["demo", "--out", str(tmp_path), "--coverage", "0.6", "--json"]) == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    rows = {r["planner"]: r for r in result["planners"]}
    assert set(rows) == {"active-hof", "active-hof-depth", "oracle", "info-gain"}
    for row in rows.values():
        assert row["stopped_by"] in ("true", "cap")
        assert row["stopped_by"] == "cap" or row["coverage_true"] >= 0.6
    assert rows["active-hof"]["own_rule_view"] is not None  # it predicts its coverage
    assert rows["active-hof-depth"]["own_rule_view"] is not None
    assert rows["info-gain"]["own_rule_view"] is None  # it has no estimate
    assert (tmp_path / "coverage.png").is_file()
    assert (tmp_path / "active-hof" / "reconstruction.ply").is_file()


def test_own_rule_view():
    assert own_rule_view([0.3, 0.7, 0.9], 0.7) == 2
    assert own_rule_view([0.3, 0.5], 0.7) is None and own_rule_view(None, 0.5) is None
