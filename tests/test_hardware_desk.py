"""The pilot-button Desk session: the robot's own API (System 5 or legacy), errors wrapped, nothing left open."""
import dataclasses

import pytest

fk = pytest.importorskip("franky", reason="franky-control is not installed (pip install -e .[hardware])")

from drivers import hardware  # noqa: E402
from drivers.cell_file import load_cell_file  # noqa: E402
from drivers.hw_clock import RealTimeClock  # noqa: E402
from tests.test_hardware_fakes import (EXAMPLE_CELL, T_R_G_HOME, FakeGripper, FakeRobot,  # noqa: E402
                                       fake_desk_class)

CHECK = [fk.PilotButtonEvent(button=fk.PilotButton.CHECK, pressed=True)]


def settings(desk_api="system5"):
    s = load_cell_file(EXAMPLE_CELL)
    api = {} if desk_api == "system5" else {"desk_api": desk_api}  # system5 is the cell file's default
    return dataclasses.replace(s, robot=dataclasses.replace(s.robot, desk_user="operator", **api))


@pytest.fixture
def franka_fakes(monkeypatch):
    """franky's Robot and Gripper replaced by fakes; returns the list of robots built."""
    robots = []

    def robot(host, relative_dynamics_factor=1.0):
        robots.append(FakeRobot(T_R_G_HOME, load_cell_file(EXAMPLE_CELL).robot.T_flange_tcp))
        return robots[-1]

    monkeypatch.setattr(fk, "Robot", robot)
    monkeypatch.setattr(fk, "Gripper", lambda host: FakeGripper())
    monkeypatch.setenv(hardware.DESK_PASSWORD_ENV, "secret")
    return robots


@pytest.mark.parametrize("desk_api, used, unused", [("system5", "Desk", "DeskWebSession"),
                                                    ("legacy", "DeskWebSession", "Desk")])
def test_each_robot_gets_the_session_of_its_desk_api(monkeypatch, franka_fakes, desk_api, used, unused):
    # button events seen at open, at the prompt (none), then the operator's press
    classes = {name: fake_desk_class(events=[[], [], CHECK]) for name in ("Desk", "DeskWebSession")}
    for name, cls in classes.items():
        monkeypatch.setattr(fk, name, cls)
    arm, _ = hardware.open_arm_and_gripper(settings(desk_api), RealTimeClock())
    (desk,) = classes[used].instances
    assert classes[unused].instances == []
    assert (desk.hostname, desk.username, desk.password) == ("172.16.0.2", "operator", "secret") and desk.is_open
    arm.teach()  # confirmed by the pilot's check button
    assert franka_fakes[0].guiding == ([True] * 6, True)
    arm.close()
    assert not desk.is_open and desk.closes == 1


def test_a_desk_error_is_a_connection_error_that_names_the_api(monkeypatch, franka_fakes):
    error = fk.FrankaAPIError("/api/system", 404, "Not Found", {}, "not found")  # a System 5 call to a Panda
    Desk = fake_desk_class(open_error=error)
    monkeypatch.setattr(fk, "Desk", Desk)
    with pytest.raises(ConnectionError, match=r"desk_api = 'system5'.*legacy") as e:
        hardware.open_arm_and_gripper(settings("system5"), RealTimeClock())
    assert e.value.__cause__ is error
    (desk,) = Desk.instances
    assert not desk.is_open and franka_fakes == []  # nothing left open; the robot was not connected


def test_the_desk_is_closed_when_the_robot_then_fails_to_connect(monkeypatch):
    Desk = fake_desk_class()
    monkeypatch.setattr(fk, "Desk", Desk)
    monkeypatch.setenv(hardware.DESK_PASSWORD_ENV, "secret")

    def no_robot(host, relative_dynamics_factor=1.0):
        raise fk.NetworkException("libfranka: Connection timeout")

    monkeypatch.setattr(fk, "Robot", no_robot)
    with pytest.raises(ConnectionError, match="robot.host"):
        hardware.open_arm_and_gripper(settings(), RealTimeClock())
    (desk,) = Desk.instances
    assert not desk.is_open and desk.closes == 1


def test_the_desk_is_closed_when_the_hand_fails_to_connect(monkeypatch, franka_fakes):
    Desk = fake_desk_class()
    monkeypatch.setattr(fk, "Desk", Desk)

    def no_hand(host):
        raise fk.NetworkException("libfranka gripper: Connection timeout")

    monkeypatch.setattr(fk, "Gripper", no_hand)
    with pytest.raises(ConnectionError, match="Franka Hand"):
        hardware.open_arm_and_gripper(settings(), RealTimeClock())
    assert not Desk.instances[0].is_open


def test_pilot_confirm_ignores_presses_from_before_the_prompt(monkeypatch, franka_fakes):
    from drivers.franka import confirm_by_pilot

    Desk = fake_desk_class(events=[[], CHECK, [], CHECK])  # [] at open; a stale press; then the real one
    desk = Desk("172.16.0.2", "operator", "secret")
    desk.open()
    desk.poll_buttons(timeout=0.0)
    confirm_by_pilot(desk)()
    assert desk.events == []  # it consumed the stale press and waited for the next


def test_desk_api_is_checked_in_the_cell_file(tmp_path):
    from drivers.cell_file import CellFileError

    path = tmp_path / "cell.toml"
    path.write_text(EXAMPLE_CELL.read_text().replace('desk_api = "system5"', 'desk_api = "fr3"'))
    with pytest.raises(CellFileError, match="robot.desk_api.*'system5', 'legacy'"):
        load_cell_file(path)
    assert load_cell_file(EXAMPLE_CELL).robot.desk_api == "system5"
