"""The policy file format: the shipped policy loads without unpickling, reproduces its recorded
episodes, and every tampering with weights or metadata is a one-line error."""

import json
import shutil

import pytest

from alhat_mj.evaluation import evaluate
from alhat_mj.learning.policies import SHIPPED_POLICY, PolicyLoadError, load_policy, policy_camera
from alhat_mj.learning.policy_file import WEIGHTS_FILE, sha256

#: the task parameters of the shipped policy's camera (it is refused in an env with another)
CAMERA = policy_camera()


@pytest.fixture
def copy(tmp_path):
    dest = tmp_path / "policy"
    shutil.copytree(SHIPPED_POLICY, dest, ignore=shutil.ignore_patterns("robustness.*"))
    return dest


def _edit_metadata(folder, change):
    meta = json.loads((folder / "metadata.json").read_text())
    change(meta)
    (folder / "metadata.json").write_text(json.dumps(meta))


def test_the_shipped_policy_is_a_policy_file_and_loads_without_pickle(monkeypatch):
    import pickle

    assert not (SHIPPED_POLICY / "model.zip").exists()
    meta = json.loads((SHIPPED_POLICY / "metadata.json").read_text())
    assert meta["weights"]["sha256"] == sha256(SHIPPED_POLICY / WEIGHTS_FILE)
    assert meta["observation"]["shape"] == [10, 32, 32]       # 8 frames + 2 wind planes

    def refuse(*args, **kwargs):
        raise AssertionError("loading the shipped policy unpickled something")

    monkeypatch.setattr(pickle, "loads", refuse)
    monkeypatch.setattr(pickle, "load", refuse)
    agent = load_policy(None, CAMERA)
    assert agent.model.observation_space.shape == (10, 32, 32)    # 8 frames + 2 wind planes


def test_the_shipped_policy_reproduces_its_recorded_test_episodes():
    """The records of ``results.json`` (``alhat results``, camera backend): the same outcomes
    and lengths, touchdown points within 0.25 m.  Not to the micrometre:
    float rounding differs between CPUs (torch's and MuJoCo's vector kernels), and a closed
    loop of ~300 decisions amplifies it — on an AMD EPYC the 20 episodes kept every outcome and
    length and moved touchdown points by up to 0.078 m from the machine that recorded them."""
    stored = next(r for r in json.loads((SHIPPED_POLICY / "results.json").read_text())
                  if r["policy"] == "sac")
    task = stored["task"]                      # the world and camera it was flown with
    assert {k: task[k] for k in CAMERA} == CAMERA
    now = evaluate(load_policy(None, task), episodes=20, seed=stored["seed"], env_kwargs=task,
                   progress=False)
    for old, new in zip(stored["records"], now.to_dict()["records"]):
        assert (old["seed"], old["outcome"], old["length"]) == (
            new["seed"], new["outcome"], new["length"])
        assert new["touchdown_position"] == pytest.approx(old["touchdown_position"], abs=0.25)


@pytest.mark.parametrize(
    "change, match",
    [
        (lambda m: (m["config"].update(action_repeat=4), m.update(action_repeat=4)),
         r"config differs from the one the weights were saved with in \['action_repeat'\]"),
        (lambda m: m["config"].update(history=[10, 30]),
         r"config differs .* \['history'\]"),
        (lambda m: m["observation"].update(pool=1), "observation layout"),
        (lambda m: m.update(format="sb3"), "metadata format 'sb3'"),
        (lambda m: m["weights"].update(sha256="0" * 64), "does not match the sha256"),
    ],
)
def test_edited_metadata_is_refused(copy, change, match):
    _edit_metadata(copy, change)
    with pytest.raises(PolicyLoadError, match=match):
        load_policy(copy, CAMERA)


def test_changed_truncated_or_missing_weights_are_refused(copy):
    weights = copy / WEIGHTS_FILE
    data = bytearray(weights.read_bytes())
    data[-1] ^= 0xFF
    weights.write_bytes(bytes(data))
    with pytest.raises(PolicyLoadError, match="does not match the sha256"):
        load_policy(copy, CAMERA)
    weights.write_bytes(bytes(data[: len(data) // 2]))
    with pytest.raises(PolicyLoadError, match="does not match the sha256"):
        load_policy(copy, CAMERA)
    weights.unlink()
    with pytest.raises(PolicyLoadError, match="policy.safetensors does not exist"):
        load_policy(copy, CAMERA)


def test_weights_saved_with_another_header_are_refused(copy):
    """Rewriting metadata.json's hash after swapping in weights whose header says another
    config is still caught by the header."""
    from safetensors.torch import load_file, save_file

    weights = copy / WEIGHTS_FILE
    from safetensors import safe_open
    with safe_open(str(weights), framework="pt") as f:
        header = f.metadata()
    config = json.loads(header["config"])
    config["pool"] = 1
    save_file(load_file(str(weights)), str(weights), metadata=dict(header,
                                                                   config=json.dumps(config)))
    _edit_metadata(copy, lambda m: m["weights"].update(sha256=sha256(weights)))
    with pytest.raises(PolicyLoadError, match=r"\['pool'\]"):
        load_policy(copy, CAMERA)


def test_the_wrapped_registered_env_takes_stock_sb3_predict_and_acts_like_the_agent():
    """``agent.wrap(env)`` + ``agent.model.predict`` fly the same episode as the agent in
    ``evaluate`` (the analytic backend gives the frames faster)."""
    import gymnasium as gym
    import numpy as np

    from alhat_mj import ENV_ID

    kwargs = {"observation_backend": "analytic", **CAMERA}
    agent = load_policy(None, kwargs)
    env = agent.wrap(gym.make(ENV_ID, **kwargs))
    assert env.observation_space == agent.model.observation_space
    obs, _ = env.reset(seed=1001)
    done = False
    while not done:
        action, _ = agent.model.predict(obs, deterministic=True)
        assert env.action_space.contains(np.asarray(action, np.float32))
        obs, _, terminated, truncated, info = env.step(action)
        done = terminated or truncated
    record = evaluate(agent, episodes=1, seed=1001, env_kwargs=kwargs, progress=False).records[0]
    assert info["outcome"] == record.outcome
    assert info["touchdown_position"] == pytest.approx(record.touchdown_position, abs=1e-9)
    with pytest.raises(ValueError, match="shape"):
        agent.wrap(gym.make(ENV_ID, image_size=(32, 32)))
