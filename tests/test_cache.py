"""The in-process caches: bounded by weight (bytes for frames), least recently used out first."""

from app.cache import LRU


def test_frames_are_bounded_in_bytes_not_in_count():
    cache = LRU(100, weigh=len)
    cache.get_or_make("a", lambda: b"x" * 60)
    cache.get_or_make("b", lambda: b"y" * 30)
    assert cache.get_or_make("a", lambda: b"never")[1]  # a is used again: b is now the oldest
    cache.get_or_make("c", lambda: b"z" * 30)           # 120 > 100: b goes
    assert cache.weight == 90
    assert not cache.get_or_make("b", lambda: b"y" * 30)[1]
    assert cache.weight <= 100


def test_a_value_heavier_than_the_cache_is_served_but_not_kept():
    cache = LRU(10, weigh=len)
    value, cached = cache.get_or_make("big", lambda: b"x" * 11)
    assert value == b"x" * 11 and not cached and cache.weight == 0
    assert not cache.get_or_make("big", lambda: b"x" * 11)[1]


def test_entries_count_one_each_by_default_and_drop_gives_their_weight_back():
    cache = LRU(2)
    for key in "abc":
        cache.get_or_make(key, lambda: object())
    assert cache.weight == 2 and not cache.get_or_make("a", object)[1]
    cache.drop(lambda k: True)
    assert cache.weight == 0


def test_expiring_values_are_forgotten_after_their_ttl_or_when_dropped():
    import time
    from app.cache import Expiring
    rows = Expiring(0.2, capacity=2)
    rows.put("a", 1)
    assert rows.get("a") == 1
    rows.put("b", 2)
    rows.put("c", 3)                      # over capacity: the oldest goes
    assert rows.get("a") is None and rows.get("c") == 3
    rows.drop("c")
    assert rows.get("c") is None
    time.sleep(0.25)
    assert rows.get("b") is None          # expired
    off = Expiring(0.0)
    off.put("a", 1)
    assert off.get("a") is None           # a TTL of 0 keeps nothing
