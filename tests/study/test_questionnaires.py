import pytest

from study.questionnaires import checked_answer, items

MODES = ["timid", "aggressive"]  # in the order the participant met them


def test_a_preference_names_the_mode_the_participant_met_in_that_place():
    second = {"preferred": "the second way the robot helped", "strength": 2}
    kept = checked_answer("preference", second, MODES)
    assert kept == {
        "modes": ["aggressive", "timid"],
        "order": MODES,
        "preferred": "aggressive",
        "strength": 2,
    }
    neither = checked_answer("preference", {"preferred": "no preference", "strength": 3}, MODES)
    assert neither["preferred"] is None and neither["strength"] == 0
    labels = [i["label"] for i in items("preference", MODES)]
    assert not any(m in label for m in MODES for label in labels)  # never the study's names


@pytest.mark.parametrize(
    "instrument, answer, says",
    [
        ("tlx", {"mental": 50}, "tlx answers exactly"),
        (
            "tlx",
            dict.fromkeys(
                ("mental", "physical", "temporal", "performance", "effort", "frustration"), 52
            ),
            "steps of 5",
        ),
        ("trust", {"trust": 8, "control": 1}, "1 to 7"),
        ("trust", {"trust": True, "control": 1}, "a number"),
        ("free_text", {"text": "x" * 2001}, "at most 2000"),
        ("preference", {"preferred": "timid", "strength": 1}, "one of"),
        ("preference", "yes", "an object"),
    ],
)
def test_a_bad_answer_is_refused_saying_what_is_wrong(instrument, answer, says):
    with pytest.raises(ValueError, match=says):
        checked_answer(instrument, answer, MODES)


def test_every_instrument_has_its_items():
    assert len(items("tlx", MODES)) == 6 and len(items("trust", MODES)) == 2
    with pytest.raises(ValueError, match="unknown instrument"):
        items("sus", MODES)
