"""``python -m verify.pipeline``: kept because the README and users' scripts run it; the driver is :mod:`verify.driver.pipeline`."""

from verify.driver.pipeline import main

if __name__ == "__main__":
    raise SystemExit(main())
