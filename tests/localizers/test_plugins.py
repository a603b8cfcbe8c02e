"""Plugins by label (MODULE:ATTRIBUTE) in the localizer and controller tables, KEY=VALUE parameters
typed from a factory's signature, the localizer contract in `localizers.register`, and the plugin
example in docs/examples."""

import pydoc
import runpy
import sys
import textwrap
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import controllers
import dock_env
import localizers
from controllers.registry import CONTROLLERS
from dock_env import CartSpec, Pose2D
from dock_env.localization import LOCALIZERS, takes_lidar
from localizers import GRParams

EXAMPLE = Path(__file__).resolve().parents[2] / "docs" / "examples" / "my_localizer.py"

PLUGIN = '''
import numpy as np
from dock_env import CartEstimate, Pose2D


class MyLoc:
    def __init__(self, cart, votes: int = 3, scale: float = 1.0, mode: str = "a", on: bool = False,
                 gains: tuple[float, ...] = (0.1,), limit: float | None = None):
        self.cart, self.votes, self.scale, self.mode, self.on, self.gains, self.limit = (
            cart, votes, scale, mode, on, gains, limit)
        self.resets = 0

    def estimate(self, points):
        return None if len(points) == 0 else CartEstimate(Pose2D(1.5, 0.0, 0.0), np.eye(3) * 1e-4)

    def reset(self):
        self.resets += 1


class Nested:
    MyLoc = MyLoc


def make_ctrl(filter=None, gain: float = 1.0):
    return {"filter": filter, "gain": gain}
'''


@pytest.fixture
def plugin(tmp_path, monkeypatch):
    """A module ``myplug`` importable from tmp_path; its labels leave both tables afterwards."""
    (tmp_path / "myplug.py").write_text(textwrap.dedent(PLUGIN))
    monkeypatch.syspath_prepend(str(tmp_path))
    yield "myplug"
    for table in (LOCALIZERS, CONTROLLERS):
        for name in [n for n in table.names() if n.startswith("myplug:")]:
            table.unregister(name)
    sys.modules.pop("myplug", None)


# ------------------------------------------------------------------ labels
def test_a_label_is_imported_and_registered_under_itself(plugin):
    assert "myplug:MyLoc" not in tuple(localizers.names())
    loc = localizers.make("myplug:MyLoc", cart=CartSpec(rail_gap=0.5), votes=5)
    assert type(loc).__name__ == "MyLoc" and loc.votes == 5 and loc.cart.rail_gap == 0.5
    assert "myplug:MyLoc" in tuple(localizers.names()) and "myplug:MyLoc" in tuple(dock_env.localizer_names())
    assert LOCALIZERS.factory("myplug:MyLoc") is sys.modules["myplug"].MyLoc  # imported once, then looked up
    assert not takes_lidar("myplug:MyLoc")
    assert type(localizers.make("myplug:Nested.MyLoc")).__name__ == "MyLoc"  # a dotted attribute path


def test_membership_checks_accept_a_label_before_it_is_used(plugin):
    assert "myplug:MyLoc" in dock_env.localizer_names()  # the validity check every study runs
    assert "myplug:MyLoc" in tuple(dock_env.localizer_names())  # ... which registered it
    assert "myplug:Missing" not in dock_env.localizer_names()
    assert "nosuchmodule_xyz:Loc" not in dock_env.localizer_names()
    assert "icp" not in dock_env.localizer_names() and "gr" in dock_env.localizer_names()


def test_label_errors_name_the_module_or_the_attribute(plugin):
    with pytest.raises(ValueError, match="cannot import module 'nosuchmodule_xyz'"):
        localizers.make("nosuchmodule_xyz:Loc")
    with pytest.raises(ValueError, match="module 'myplug' has no attribute 'Missing'"):
        localizers.make("myplug:Missing")
    with pytest.raises(ValueError, match="expected MODULE:ATTRIBUTE"):
        localizers.make("myplug:")
    with pytest.raises(ValueError, match="unknown localizer 'icp'; valid: oracle, gr, gr_faithful, cl"):
        localizers.make("icp")
    with pytest.raises(ValueError, match=r"unknown parameter\(s\) \['nope'\] for localizer 'myplug:MyLoc'"):
        localizers.make("myplug:MyLoc", nope=1)
    with pytest.raises(ValueError, match="without spaces, '\\+' or ':'"):
        localizers.register("mine:x", lambda cart: None)


def test_the_env_runs_a_localizer_given_by_label(plugin):
    env = gym.make("CartDock-v2", scenario="SC", localizer="myplug:MyLoc")
    try:
        _, info = env.reset(seed=0)
        assert info["estimate"].pose == Pose2D(1.5, 0.0, 0.0)
        _, _, _, _, info = env.step(np.zeros(2, dtype=np.float32))
        assert info["estimate"].pose == Pose2D(1.5, 0.0, 0.0)
    finally:
        env.close()


def test_controller_labels_resolve_with_a_filter(plugin):
    assert controllers.parse_label("myplug:make_ctrl+ekf") == ("myplug:make_ctrl", {"filter": "ekf"})
    assert controllers.make_from_label("myplug:make_ctrl+ukf", gain=2.0) == {"filter": "ukf", "gain": 2.0}
    assert "myplug:make_ctrl" in controllers.names()
    with pytest.raises(ValueError, match="cannot import module 'nosuchmodule_xyz'"):
        controllers.parse_label("nosuchmodule_xyz:Ctrl+ekf")
    with pytest.raises(ValueError, match="no attribute 'Missing'"):
        controllers.make("myplug:Missing")
    with pytest.raises(ValueError, match="unknown filter 'kalman'"):
        controllers.parse_label("myplug:make_ctrl+kalman")
    with pytest.raises(ValueError, match="unknown controller 'mpc' in 'mpc'; valid: pid, pid_fast, ppo, sac"):
        controllers.parse_label("mpc")


# ------------------------------------------------------------------ KEY=VALUE parameters
def test_params_are_typed_from_the_signature(plugin):
    params = localizers.parse_params("myplug:MyLoc", ["votes=6", "scale=0.5", "mode=b", "on=true",
                                                      "gains=0.1, 0.2", "limit=none"])
    assert params == {"votes": 6, "scale": 0.5, "mode": "b", "on": True, "gains": (0.1, 0.2), "limit": None}
    assert type(params["scale"]) is float and type(params["votes"]) is int
    assert localizers.parse_params("myplug:MyLoc", ["limit=2", "on=off"]) == {"limit": 2.0, "on": False}
    assert localizers.make("myplug:MyLoc", **params).gains == (0.1, 0.2)
    assert localizers.parse_params(sys.modules["myplug"].MyLoc, []) == {}  # a factory, not a name


def test_params_of_the_shipped_tables():
    params = localizers.parse_params("gr", ["votes=6", "refine=false", "theta_max=0.1", "descriptor_points=longer"])
    assert params == {"votes": 6, "refine": False, "theta_max": 0.1, "descriptor_points": "longer"}
    assert localizers.make("gr", **params).params.votes == 6
    assert localizers.parse_params("gr_faithful", ["votes=7"]) == {"votes": 7}
    assert localizers.parse_params("cl", ["gap_max=0.2"]) == {"gap_max": 0.2}
    assert localizers.parse_params("oracle", ["dropout=0.5"]) == {"dropout": 0.5}
    pid = controllers.parse_params("pid+ekf", ["kp=2", "lookahead=0.5", "path=policy.zip"])
    assert pid == {"kp": 2.0, "lookahead": 0.5, "path": "policy.zip"}
    assert controllers.make("pid", **{k: v for k, v in pid.items() if k != "path"}).params.kp == 2.0
    assert controllers.parse_params("ppo", ["device=cuda"]) == {"device": "cuda"}


def test_bad_params_name_the_key():
    with pytest.raises(ValueError, match="unknown localizer 'gr' parameter 'vote'; valid keys: resolution, .*votes"):
        localizers.parse_params("gr", ["vote=6"])
    with pytest.raises(ValueError, match="localizer 'gr' parameter votes='six': expected an int"):
        localizers.parse_params("gr", ["votes=six"])
    with pytest.raises(ValueError, match="parameter refine='maybe': expected a bool"):
        localizers.parse_params("gr", ["refine=maybe"])
    with pytest.raises(ValueError, match="parameter 'votes' is not KEY=VALUE; valid keys: "):
        localizers.parse_params("gr", ["votes"])
    with pytest.raises(ValueError, match="parameter 'votes' is given twice"):
        localizers.parse_params("gr", ["votes=6", "votes=7"])
    for given in ("cart", "lidar"):  # the env's stage passes these itself
        with pytest.raises(ValueError, match=f"unknown localizer 'gr' parameter '{given}'"):
            localizers.parse_params("gr", [f"{given}=1"])
    with pytest.raises(ValueError, match="unknown controller 'pid' parameter 'filter'.*kp"):
        controllers.parse_params("pid", ["filter=ekf"])  # the label's +FILTER gives it
    with pytest.raises(ValueError, match="parameter filter_params='x': a dict | None cannot be given as KEY=VALUE"):
        controllers.parse_params("pid", ["filter_params=x"])
    with pytest.raises(ValueError, match="unknown localizer 'icp'"):
        localizers.parse_params("icp", ["votes=6"])


def test_a_dataclass_keyword_takes_its_fields_as_keys():
    def factory(cart, params: GRParams | None = None, window: tuple[float, float] = (0.0, 1.0)):
        return params

    params = localizers.parse_params(factory, ["votes=6", "refine=false", "window=0.1,0.2"])
    assert params == {"window": (0.1, 0.2), "params": GRParams(votes=6, refine=False)}
    with pytest.raises(ValueError, match="GRParams.votes"):  # the dataclass's own checks run
        localizers.parse_params(factory, ["votes=0"])
    with pytest.raises(ValueError, match="parameter window='0.1': expected 2 comma-separated values"):
        localizers.parse_params(factory, ["window=0.1"])


# ------------------------------------------------------------------ the contract and the example
def test_register_states_the_estimate_contract():
    text = pydoc.render_doc(localizers.register, renderer=pydoc.plaintext)
    for phrase in ("frame R", "(N, 2)", "metres", "N >= 0", "CartEstimate | None", "prior", "reset()",
                   "covariance", "MODULE:ATTRIBUTE"):
        assert phrase in text, phrase
    assert "predict(obs" in pydoc.render_doc(controllers.register, renderer=pydoc.plaintext)


def test_the_plugin_example_runs_an_episode(capsys):
    try:
        runpy.run_path(str(EXAMPLE), run_name="__main__")
    finally:
        LOCALIZERS.unregister("cart_extent")
    assert "estimates on" in capsys.readouterr().out


def test_the_plugin_example_is_a_label_too(monkeypatch):
    monkeypatch.syspath_prepend(str(EXAMPLE.parent))
    try:
        loc = localizers.make("my_localizer:CartExtent", max_range=2.0)
        assert loc.estimate(np.zeros((0, 2))) is None
        assert "cart_extent" in localizers.names()  # its import registers its own name as well
    finally:
        for name in ("cart_extent", "my_localizer:CartExtent"):
            LOCALIZERS.unregister(name)
        sys.modules.pop("my_localizer", None)
