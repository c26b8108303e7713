"""One server per data dir, in process: a second lock (or app) on a held data dir is refused."""
import warnings

import pytest

from service.app import create_app
from service.config import Settings
from service.lock import DataDirBusy, DataDirLock

with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    from fastapi.testclient import TestClient


def test_a_held_data_dir_refuses_a_second_lock_and_a_second_app(tmp_path):
    first = DataDirLock(tmp_path).acquire()
    with pytest.raises(DataDirBusy, match=r"in use by another primo serve \(pid \d+ on "):
        DataDirLock(tmp_path).acquire()
    with pytest.raises(DataDirBusy):
        with TestClient(create_app(Settings(data_dir=tmp_path, workers=0))):
            pass
    first.release()
    with TestClient(create_app(Settings(data_dir=tmp_path, workers=0))) as client:
        assert client.get("/healthz").status_code == 200
        with pytest.raises(DataDirBusy):
            DataDirLock(tmp_path).acquire()
    DataDirLock(tmp_path).acquire().release()  # the app released it at shutdown
