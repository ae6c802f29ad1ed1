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
