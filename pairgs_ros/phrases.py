"""What a query's words say (for stage Q): whether a noun phrase names several things, and the
modifier of a compound noun phrase ("mug" of "the mug handle").

Word lists and lemminflect's English lexicon only: no parser, no model.
"""

from __future__ import annotations

from typing import Optional

#: words after which a noun phrase's head has ended ("a device *for* taking photos")
_HEAD_ENDS = frozenset("of for with on in at near under over from by to that which who behind beside between "
                       "next inside outside above below".split())
_PLURAL_DETERMINERS = frozenset("all both every these those several many some two three four five six seven eight "
                                "nine ten".split())
_SINGULAR_DETERMINERS = frozenset("a an one this that each".split())


def is_plural_phrase(text: str) -> bool:
    """Whether ``text`` names several things ("red balls", "all the mugs", "two jenga blocks").

    The head noun is the last word before a preposition or relative pronoun; it is plural when
    its noun lemma (lemminflect's English lexicon) differs from it. A leading singular
    determiner ("a", "one") wins; a plural one ("all", "both", a number from two) decides.
    """
    words = [w.strip(".,;:!?\"'()").lower() for w in text.split()]
    words = [w for w in words if w]
    if not words:
        return False
    if words[0] in _SINGULAR_DETERMINERS:
        return False
    if words[0] in _PLURAL_DETERMINERS or (words[0].isdigit() and int(words[0]) >= 2):
        return True
    head = words
    for index, word in enumerate(words):
        if index > 0 and word in _HEAD_ENDS:
            head = words[:index]
            break
    noun = head[-1]
    if not noun.isalpha():
        return False
    from lemminflect import getLemma

    lemmas = getLemma(noun, upos="NOUN")
    return bool(lemmas) and noun not in lemmas


def compound_modifier(text: str) -> Optional[str]:
    """The words before the head noun of a compound noun phrase ("mug" of "the mug handle",
    "bath toy" of "a bath toy bird"), None for one content word or a phrase with a preposition
    or relative pronoun ("the handle of the mug" names its part another way)."""
    words = [w.strip(".,;:!?\"'()").lower() for w in text.split()]
    words = [w for w in words if w and w not in _SINGULAR_DETERMINERS and w not in _PLURAL_DETERMINERS
             and w != "the"]
    if len(words) < 2 or any(w in _HEAD_ENDS for w in words):
        return None
    return " ".join(words[:-1])
