import pytest

from exohil.bus.connect import BusConfigError, resolve
from exohil.tools.cli.main import main


def test_flags_win(monkeypatch):
    monkeypatch.setenv("CAN_INTERFACE", "virtual")
    c = resolve("socketcan", "vcan0", None)
    assert (c.interface, c.channel, c.source) == ("socketcan", "vcan0", "flags")


def test_python_can_environment_is_used(monkeypatch):
    monkeypatch.setenv("CAN_INTERFACE", "socketcan")
    monkeypatch.setenv("CAN_CHANNEL", "vcan0")
    c = resolve(None, None, None)
    assert (c.interface, c.channel, c.source) == ("socketcan", "vcan0", "python-can config")


def test_nothing_configured_means_the_embedded_bus(monkeypatch, tmp_path):
    for var in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE", "CAN_CONFIG"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("HOME", str(tmp_path))
    assert resolve(None, None, None).is_embedded


@pytest.mark.parametrize("args, message", [
    (("nosuchbus", "x", None), "--interface nosuchbus: unknown; expected one of "),
    ((None, "vcan0", None), "--channel vcan0: expected --interface too"),
    (("socketcan", "vcan0", 5), "--bitrate: expected 10000 to 8000000 bit/s, got 5"),
])
def test_bad_bus_values_are_one_line_errors(args, message):
    with pytest.raises(BusConfigError) as info:
        resolve(*args)
    assert str(info.value).startswith(message)


def test_rehearse_reports_bad_bus_values_in_one_line(capsys, tmp_path):
    assert main(["rehearse", "-i", "nosuchbus", "-c", "x", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: --interface nosuchbus: unknown") and err.count("\n") == 1


def _parsed(argv):
    import argparse
    from exohil.bus.connect import add_bus_arguments
    p = argparse.ArgumentParser()
    add_bus_arguments(p)
    return p.parse_args(argv)


def test_python_can_options_reach_the_bus_and_the_children_as_given(capsys):
    from exohil.bus.connect import child_args, resolve_args
    argv = ["-i", "virtual", "-c", "rig", "-b", "500000", "--fd", "--data-bitrate", "2000000",
            "--timing", "f_clock=8000000", "brp=1", "tseg1=5", "tseg2=2", "sjw=1", "nof_samples=1",
            "--filter", "180:7f0", "--bus-kwargs", "app_name=Rig", "serial=1234"]
    config = resolve_args(_parsed(argv))
    assert config.options["fd"] is True and config.options["data_bitrate"] == 2_000_000
    assert config.options["can_filters"] == [{"can_id": 0x180, "can_mask": 0x7F0}]
    assert (config.options["app_name"], config.options["serial"]) == ("Rig", 1234)
    again = resolve_args(_parsed(child_args(config)))       # what a child process opens
    assert again == config


def test_python_can_options_without_an_interface_are_one_line(monkeypatch, tmp_path):
    from exohil.bus.connect import resolve_args
    for var in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE", "CAN_CONFIG"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("HOME", str(tmp_path))
    with pytest.raises(BusConfigError, match="fd: options of a python-can interface; expected -i/--interface too"):
        resolve_args(_parsed(["--fd"]))
