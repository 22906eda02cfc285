import pytest

from exohil.bus.connect import BusConfigError, resolve
from exohil.tools.cli import main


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
