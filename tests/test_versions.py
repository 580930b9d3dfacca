"""The installed dependencies are the tested ones (spgjax/versions.py); a new release fails here, not for a user."""

from spgjax import versions


def test_installed_versions_are_the_tested_set():
    message = versions.drift_message()
    assert message is None, message


def test_release_line():
    assert versions.release_line("4.0.1") == "4.0"
    assert versions.release_line("0.10.2.dev20261201") == "0.10"
    assert versions.release_line("3") == "3.0"


def test_drift_message_names_packages_versions_and_fix(monkeypatch):
    fake = {"mujoco": "4.1.0", "mujoco-mjx": "4.1.0", "flax": None, "jax": "0.10.9"}
    monkeypatch.setattr(versions, "installed", lambda p: fake[p] if p in fake else
                        versions.TESTED[p][0] + ".1" if p in versions.TESTED else None)
    assert versions.drift() == [("flax", None), ("mujoco", "4.1.0"), ("mujoco-mjx", "4.1.0")]
    message = versions.drift_message()
    assert "\n" not in message
    assert "mujoco 4.1.0 (tested 4.0.x)" in message and "flax missing" in message
    assert "fix: pip install 'flax==0.12.*' 'mujoco==4.0.*' 'mujoco-mjx==3.17.*'" in message
    monkeypatch.setattr(versions, "installed", lambda p: {**versions.TESTED, **versions.OPTIONAL}[p][-1] + ".3")
    assert versions.drift_message() is None


def test_optional_packages_count_only_where_installed(monkeypatch):
    monkeypatch.setattr(versions, "installed", lambda p: versions.TESTED[p][0] + ".0" if p in versions.TESTED else
                        {"gymnasium": "2.0.0"}.get(p))
    assert versions.drift() == [("gymnasium", "2.0.0")]
