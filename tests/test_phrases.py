from pairgs_ros.phrases import compound_modifier, is_plural_phrase


def test_compound_modifier_is_the_words_before_the_head_noun():
    assert compound_modifier("The mug handle!") == "mug" and compound_modifier("a bath toy bird") == "bath toy"
    assert compound_modifier("two jenga blocks") == "jenga"
    assert compound_modifier("mug") is None and compound_modifier("a cup") is None
    assert compound_modifier("the handle of the mug") is None


def test_a_plural_phrase_is_told_by_its_head_noun_or_its_determiner():
    assert is_plural_phrase("red balls") and is_plural_phrase("all the mugs") and is_plural_phrase("two jenga blocks")
    assert is_plural_phrase("the cups of coffee")  # the head ends before "of"
    assert not is_plural_phrase("a device for taking photos") and not is_plural_phrase("one of the balls")
    assert not is_plural_phrase("glass") and not is_plural_phrase("a mug")
