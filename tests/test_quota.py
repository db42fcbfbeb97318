"""The per-client upload quota: a sliding hour of bytes per client address."""

from app.quota import WINDOW_S, UploadQuota


class Clock:
    def __init__(self) -> None:
        self.now = 1000.0

    def __call__(self) -> float:
        return self.now


def test_uploads_within_the_quota_pass_and_the_next_one_waits_for_the_oldest_to_expire():
    clock = Clock()
    q = UploadQuota(100, clock)
    assert q.admit("a", 60) is None
    clock.now += 100
    assert q.admit("a", 30) is None
    wait = q.admit("a", 20)                    # 110 > 100: the first 60 must leave first
    assert wait == WINDOW_S - 100
    assert q.admit("b", 100) is None           # another client has its own window
    clock.now += wait
    assert q.admit("a", 20) is None


def test_an_upload_larger_than_the_whole_quota_is_told_to_wait_a_full_window():
    q = UploadQuota(100, Clock())
    assert q.admit("a", 101) == WINDOW_S


def test_zero_means_no_limit():
    q = UploadQuota(0, Clock())
    assert all(q.admit("a", 10**12) is None for _ in range(3))


def test_clients_whose_window_is_empty_are_forgotten():
    clock = Clock()
    q = UploadQuota(100, clock)
    for i in range(1000):  # a thousand addresses, each seen once
        q.admit(f"10.0.{i // 256}.{i % 256}", 10)
    assert len(q) == 1000
    clock.now += WINDOW_S + 1
    assert q.admit("10.9.9.9", 10) is None
    assert len(q) == 1
