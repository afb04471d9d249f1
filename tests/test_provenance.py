"""What a result records about its host: the CPU and the renderer's system packages."""

import sys

from gap_rl.grid.provenance import cpu_description, host_info, system_package_versions

CPUINFO = """processor\t: 0
model name\t: AMD EPYC 7B13
flags\t\t: fpu sse sse2 sse4_2 avx avx2 fma

processor\t: 1
model name\t: Another CPU
flags\t\t: fpu avx512f
"""


def test_cpu_description_reads_the_first_processor(tmp_path):
    path = tmp_path / "cpuinfo"
    path.write_text(CPUINFO)
    assert cpu_description(str(path)) == {"model": "AMD EPYC 7B13", "simd": ["sse4_2", "avx", "avx2", "fma"]}


def test_cpu_description_without_the_file_or_its_fields(tmp_path):
    assert cpu_description(str(tmp_path / "missing")) == {"model": None, "simd": None}
    path = tmp_path / "cpuinfo"
    path.write_text("processor\t: 0\n")
    assert cpu_description(str(path)) == {"model": None, "simd": None}


def test_system_package_versions_says_none_for_missing_packages_and_tools(tmp_path):
    fake = tmp_path / "query.py"  # prints a version for "present", fails for anything else
    fake.write_text("import sys\nif sys.argv[1] != 'present':\n    sys.exit(1)\nprint('1.2-3')\n")
    assert system_package_versions(("present", "absent"), query=(sys.executable, str(fake))) == {
        "present": "1.2-3", "absent": None}
    assert system_package_versions(("present",), query=(str(tmp_path / "no-such-tool"),)) == {"present": None}


def test_host_info_records_cpu_and_renderer_packages():
    info = host_info()
    assert set(info["cpu"]) == {"model", "simd"}
    assert "mesa-vulkan-drivers" in info["renderer_packages"]
