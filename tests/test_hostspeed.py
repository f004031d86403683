"""What a run records of its host: the CPU's model and the speed of a fixed kernel."""

import math
import platform

import pytest

from vebench import hostspeed, results

# The first two processors of /proc/cpuinfo on one of this project's hosts (abridged).
EPYC = """processor\t: 0
vendor_id\t: AuthenticAMD
cpu family\t: 23
model\t\t: 1
model name\t: AMD EPYC
stepping\t: 2
cpu MHz\t\t: 1996.249

processor\t: 1
vendor_id\t: AuthenticAMD
cpu family\t: 25
model\t\t: 17
model name\t: AMD EPYC 9654
"""


def test_cpu_model_names_the_first_processor_with_its_family_and_model():
    assert hostspeed.cpu_model(EPYC) == "AMD EPYC (family 23, model 1)"


def test_cpu_model_without_family_is_the_name_alone():
    text = "processor\t: 0\nmodel name\t: Some CPU @ 2.0GHz\n"
    assert hostspeed.cpu_model(text) == "Some CPU @ 2.0GHz"


def test_cpu_model_without_cpuinfo_falls_back_to_the_platform():
    assert hostspeed.cpu_model("") == (platform.processor() or platform.machine())


def test_gflops_counts_two_n_cubed_operations_per_product():
    # 8 products of 256 x 256 matrices: 8 * 2 * 256^3 = 268,435,456 operations; in 0.01 s,
    # 26.8435456 GFLOP/s.
    assert hostspeed.gflops(256, 8, 0.01) == pytest.approx(26.8435456)


def test_the_host_speed_is_measured_and_finite():
    speed = hostspeed.matmul_gflops()
    assert math.isfinite(speed) and speed > 0
    assert hostspeed.matmul_gflops() > 0  # the compiled kernel is reused


def test_provenance_records_the_cpu_model():
    assert results.provenance()["host_cpu"] == hostspeed.cpu_model()
