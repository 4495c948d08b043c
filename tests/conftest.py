import pytest
import taichi as ti


@pytest.fixture(scope="session", autouse=True)
def ti_cpu():
    """Taichi is initialised once per process: CPU, f64, two threads."""
    ti.init(arch=ti.cpu, default_fp=ti.f64, cpu_max_num_threads=2, offline_cache=True,
            log_level=ti.WARN)
    yield
