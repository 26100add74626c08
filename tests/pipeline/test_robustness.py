"""pipeline.tools.robustness: the generator of studies/robustness.yaml."""
import pytest
import yaml

from pipeline.study import loading as study
from pipeline.tools import robustness


def test_the_committed_study_is_what_its_generator_draws():
    committed = yaml.safe_load(robustness.TARGET.read_text())
    assert robustness.build(24, 2026) == committed


def test_another_seed_to_another_file_is_a_valid_study_of_its_own_name(tmp_path, capsys):
    out = tmp_path / "new" / "oos_7.yaml"
    robustness.main(["2", "7", "--out", str(out)])
    loaded = study.load(out)
    assert loaded.name == "oos_7" and len(loaded.scenarios) == 2
    assert "seed 7" in yaml.safe_load(out.read_text())["description"]


@pytest.mark.parametrize("argv", [["0"], ["two"], ["2", "7", "--bogus"]])
def test_bad_arguments_are_refused_with_a_message_not_a_traceback(argv, capsys):
    with pytest.raises(SystemExit) as stopped:
        robustness.main(argv)
    assert stopped.value.code == 2
    assert "error:" in capsys.readouterr().err
