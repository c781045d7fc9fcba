"""bundle.views.display_set: which basis images to *show* (raw or denoised copies)."""

from __future__ import annotations

from lightloop.bundle import display_set

RAW = {"fixtures": {"F1": "lm/f1.exr", "F2": "lm/f2.exr"}, "times": ["", "lm/t1.exr", "lm/t2.exr"]}


def test_without_denoised_copies_the_raw_set_is_shown():
    fx, times, used = display_set(RAW)
    assert fx == RAW["fixtures"] and times == RAW["times"] and not used


def test_denoised_copies_replace_raw_entries_one_by_one():
    entry = dict(RAW, denoised={"fixtures": {"F1": "lm/denoised/f1.exr"},
                                "times": ["", "", "lm/denoised/t2.exr"]})
    fx, times, used = display_set(entry)
    assert used
    assert fx == {"F1": "lm/denoised/f1.exr", "F2": "lm/f2.exr"}       # F2 has no copy: raw
    assert times == ["", "lm/t1.exr", "lm/denoised/t2.exr"]           # night stays ""
    # asking for the raw set ignores the copies
    fx, times, used = display_set(entry, denoised=False)
    assert fx == RAW["fixtures"] and times == RAW["times"] and not used


def test_a_denoised_time_list_of_the_wrong_length_is_ignored():
    entry = dict(RAW, denoised={"fixtures": {}, "times": ["x.exr"]})
    fx, times, used = display_set(entry)
    assert times == RAW["times"] and not used
