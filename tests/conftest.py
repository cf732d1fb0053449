"""Every test runs on the variant named by RELIEF_VARIANT (default llvm_ad_rgb)
with relief's plugins registered."""
import mitsuba as mi
import pytest

import mitsuba_plugins

mitsuba_plugins.register()


@pytest.fixture(autouse=True)
def _relief_variant():
    # A test may switch variant; put the requested one back, plugins included.
    yield
    mitsuba_plugins.register(mitsuba_plugins.requested_variant())
