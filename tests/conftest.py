"""Physics tests run in float64 (the precision switch of fibrejax.precision)."""
import fibrejax.precision as _p

_p.set_precision("float64")

import pytest  # noqa: E402


@pytest.fixture(scope="session")
def calibration_bed(tmp_path_factory):
    """Folder of a calibration of configs/calibrate.toml that deposited its bed (bed.h5),
    once per session (tests/_beds.py)."""
    from _beds import calibration_bed as deposit
    return deposit(tmp_path_factory.mktemp("calibration_bed"))


@pytest.fixture(autouse=True)
def _float64_again():
    """A test that runs the command line takes its config's precision (float32 by default):
    the next test starts in float64 again, whatever the order the suite runs in."""
    yield
    if _p.get_precision() != "float64":
        _p.set_precision("float64")


@pytest.fixture(autouse=True, scope="module")
def _release_compiled_programs():
    """Drop JAX's compiled programs after each test module. Every XLA:CPU executable keeps
    memory mappings of its own; a whole-suite process otherwise accumulates them past the
    kernel's per-process limit (vm.max_map_count, 65530 by default) and LLVM then fails with
    "Cannot allocate memory" about 330 tests in."""
    yield
    import gc

    import jax
    jax.clear_caches()
    gc.collect()
