"""Faults, each with real servers: Redis SIGKILLed and restarted empty, the API SIGKILLed
mid-enqueue and mid-job, PostgreSQL SIGKILLed, a worker SIGKILLed, the output disk full.
Every job ends with every frame once and whole, or (a full disk) fails cleanly with the
reason. The figures are docs/service.md's fault table (tests/support/service_report.py)."""

from __future__ import annotations

import shutil

import pytest

from tests.support import faults

CLEAN = faults.CLEAN


def _clean(r):
    return {k: r[k] for k in CLEAN}


def test_redis_killed_and_restarted_mid_job(tmp_path, assets):
    if shutil.which("redis-server") is None:
        pytest.skip("redis-server is not installed")
    r = faults.redis_killed(tmp_path, assets)
    assert r["done"] == r["jobs"] and _clean(r) == CLEAN, r


def test_api_killed_mid_enqueue(tmp_path, assets):
    r = faults.api_killed_mid_enqueue(tmp_path, assets)
    assert r["sent_before_kill"] < r["frames"], r  # it was killed before every message went
    assert r["done"] == 1 and _clean(r) == CLEAN, r


def test_api_killed_mid_job(tmp_path, assets):
    r = faults.api_killed_mid_job(tmp_path, assets)
    assert r["done"] == 1 and _clean(r) == CLEAN, r


def test_postgres_killed_mid_job(tmp_path, assets, postgres):
    r = faults.postgres_killed(tmp_path, assets, postgres)
    assert r["status_while_down"] == [503, 503], r  # GET /v1/jobs/{id} and /readyz
    assert r["done"] == r["jobs"] and _clean(r) == CLEAN, r


def test_worker_killed_mid_chunk(tmp_path, assets):
    if shutil.which("redis-server") is None:
        pytest.skip("redis-server is not installed")
    r = faults.worker_killed(tmp_path, assets)
    assert r["done"] == 1 and r["retries"] >= 1 and _clean(r) == CLEAN, r


def test_full_disk_fails_the_job_cleanly(tmp_path, assets):
    r = faults.disk_full(tmp_path, assets)
    assert r["state"] == "failed", r
    assert r["error"].endswith("No space left on device writing the outputs"), r
    assert str(tmp_path) not in r["error"] and r["tmp_files"] == 0, r
