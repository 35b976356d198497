"""Small dataset files in the layouts the field ships, for gea's data readers.

Run from the repository root:  /usr/bin/python3 tools/golden/datasets.py
(h5py from Debian's python3-h5py, protobuf from python3-protobuf, numpy.)
Seeded: the same files on every run. Writes into tests/data/:

  robomimic_lift.hdf5        robomimic: data/demo_<i>/{actions, obs/*, rewards, dones},
                             num_samples per demo, data's total and env_args, mask/train
  libero_demo.hdf5           LIBERO (robomimic's layout): data/demo_<i>/{actions, obs/joint_states}
  maniskill_traj.h5 (+ .json) ManiSkill: traj_<i>/{actions, success, env_states}
  hdf5_custom.h5             another layout: episodes/<name>/act (read with a key)
  hdf5_wrong_type.hdf5       robomimic layout whose actions are strings
  hdf5_bad_num_samples.hdf5  robomimic layout whose num_samples disagrees with the actions
  openx_toy/                 RLDS as TensorFlow Datasets writes it: features.json,
                             dataset_info.json, two shards of two episodes, action [7]
  openx_dict/                RLDS with a FeaturesDict action (fractal's fields, 13 values)
  openx_wrong_type/          RLDS whose steps/action is an int64 list for a float32 spec
  android_control_toy.tfrecord.gz       Android Control: GZIP TFRecord of tf.train.Example
  android_control_toy_expected.json     each step's target text, computed here
  android_control_wrong_type.tfrecord.gz  goal stored as an int64 list
  android_control_bad_counts.tfrecord.gz  as many actions as screenshots
  android_control_bad_crc.tfrecord.gz     a valid GZIP stream holding a record with a wrong CRC
  openvla_dataset_statistics.json   OpenVLA's statistics of robomimic_lift's actions (numpy)
  lerobot_stats.json                LeRobot's stats.json of maniskill_traj's actions

The TFRecord framing (masked CRC32C) and the protocol buffers are written here
independently of gea's reader: protobuf's own serialiser, from a descriptor of
TensorFlow's example.proto built at run time (TensorFlow itself is not needed).
"""
import json
import os
import struct
import zlib

import h5py
import numpy as np
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

OUT = os.path.join(os.path.dirname(__file__), "..", "..", "tests", "data")
RNG = np.random.default_rng(1301)


# ---------------------------------------------------------------- example.proto
def _example_classes():
    f = descriptor_pb2.FileDescriptorProto(name="gea_example.proto", package="tensorflow", syntax="proto3")
    LABEL_REP = descriptor_pb2.FieldDescriptorProto.LABEL_REPEATED
    LABEL_OPT = descriptor_pb2.FieldDescriptorProto.LABEL_OPTIONAL
    T = descriptor_pb2.FieldDescriptorProto

    def msg(name, fields, nested=()):
        m = f.message_type.add(name=name)
        for n in nested:
            m.nested_type.add().CopyFrom(n)
        for fname, num, ftype, label, tname in fields:
            fd = m.field.add(name=fname, number=num, type=ftype, label=label)
            if tname:
                fd.type_name = tname
        return m

    msg("BytesList", [("value", 1, T.TYPE_BYTES, LABEL_REP, None)])
    msg("FloatList", [("value", 1, T.TYPE_FLOAT, LABEL_REP, None)])
    msg("Int64List", [("value", 1, T.TYPE_INT64, LABEL_REP, None)])
    feat = msg("Feature", [("bytes_list", 1, T.TYPE_MESSAGE, LABEL_OPT, ".tensorflow.BytesList"),
                           ("float_list", 2, T.TYPE_MESSAGE, LABEL_OPT, ".tensorflow.FloatList"),
                           ("int64_list", 3, T.TYPE_MESSAGE, LABEL_OPT, ".tensorflow.Int64List")])
    feat.oneof_decl.add(name="kind")
    for fd in feat.field:
        fd.oneof_index = 0

    def map_entry(name, value_type):
        e = descriptor_pb2.DescriptorProto(name=name)
        e.field.add(name="key", number=1, type=T.TYPE_STRING, label=LABEL_OPT)
        e.field.add(name="value", number=2, type=T.TYPE_MESSAGE, label=LABEL_OPT, type_name=value_type)
        e.options.map_entry = True
        return e

    msg("Features", [("feature", 1, T.TYPE_MESSAGE, LABEL_REP, ".tensorflow.Features.FeatureEntry")],
        [map_entry("FeatureEntry", ".tensorflow.Feature")])
    msg("Example", [("features", 1, T.TYPE_MESSAGE, LABEL_OPT, ".tensorflow.Features")])
    pool = descriptor_pool.DescriptorPool()
    pool.Add(f)
    factory = message_factory.MessageFactory(pool)
    get = getattr(message_factory, "GetMessageClass", None)
    cls = {}
    for name in ("Feature", "Features", "Example"):
        d = pool.FindMessageTypeByName("tensorflow." + name)
        cls[name] = get(d) if get else factory.GetPrototype(d)
    return cls


PB = _example_classes()


def example(features):
    """features: name -> ("bytes"|"float"|"int64", list of values)."""
    ex = PB["Example"]()
    for name, (kind, values) in features.items():
        feat = ex.features.feature[name]
        if kind == "bytes":
            feat.bytes_list.value.extend(v if isinstance(v, bytes) else v.encode() for v in values)
        elif kind == "float":
            feat.float_list.value.extend(float(v) for v in values)
        else:
            feat.int64_list.value.extend(int(v) for v in values)
    return ex.SerializeToString(deterministic=True)


# ---------------------------------------------------------------- TFRecord
def _crc32c_table():
    table = []
    for i in range(256):
        c = i
        for _ in range(8):
            c = (c >> 1) ^ 0x82F63B78 if c & 1 else c >> 1
        table.append(c)
    return table


_CRC_TABLE = _crc32c_table()


def crc32c(data):
    c = 0xFFFFFFFF
    for b in data:
        c = _CRC_TABLE[(c ^ b) & 0xFF] ^ (c >> 8)
    return c ^ 0xFFFFFFFF


assert crc32c(b"123456789") == 0xE3069283  # the check value of CRC-32C


def masked_crc(data):
    c = crc32c(data)
    return (((c >> 15) | (c << 17)) + 0xA282EAD8) & 0xFFFFFFFF


def tfrecord_bytes(records, corrupt_data_crc_of=None):
    out = bytearray()
    for i, r in enumerate(records):
        length = struct.pack("<Q", len(r))
        crc = masked_crc(r) ^ (1 if i == corrupt_data_crc_of else 0)
        out += length + struct.pack("<I", masked_crc(length)) + r + struct.pack("<I", crc)
    return bytes(out)


def write_tfrecord(path, records, gzip=False, **kw):
    data = tfrecord_bytes(records, **kw)
    if gzip:
        # A fixed mtime keeps the bytes the same on every run.
        import gzip as gz
        with open(path, "wb") as raw, gz.GzipFile(fileobj=raw, mode="wb", mtime=0, filename="") as f:
            f.write(data)
    else:
        with open(path, "wb") as f:
            f.write(data)


# ---------------------------------------------------------------- PNG
def png(rgb):
    """An 8-bit RGB PNG of an H x W x 3 uint8 array (zlib only)."""
    h, w, _ = rgb.shape
    raw = b"".join(b"\x00" + rgb[y].tobytes() for y in range(h))

    def chunk(kind, payload):
        return struct.pack(">I", len(payload)) + kind + payload + struct.pack(">I", zlib.crc32(kind + payload))

    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
            + chunk(b"IDAT", zlib.compress(raw, 9)) + chunk(b"IEND", b""))


# ---------------------------------------------------------------- HDF5
def smooth_actions(n, d, scale=1.0):
    """Correlated, smooth trajectories with a +-1 gripper in the last dim."""
    t = np.linspace(0, 1, n)[:, None]
    freq = RNG.uniform(0.5, 3.0, size=(1, d))
    phase = RNG.uniform(0, 2 * np.pi, size=(1, d))
    a = scale * np.sin(2 * np.pi * freq * t + phase) + 0.05 * RNG.standard_normal((n, d))
    a[:, -1] = np.where(t[:, 0] < RNG.uniform(0.3, 0.7), -1.0, 1.0)
    return a


def robomimic_file(path, demo_lengths, d, obs, env_name):
    with h5py.File(path, "w") as f:
        data = f.create_group("data")
        total = 0
        for i, n in demo_lengths:
            g = data.create_group(f"demo_{i}")
            g.create_dataset("actions", data=smooth_actions(n, d))  # float64, as robomimic stores them
            g.create_dataset("rewards", data=np.zeros(n))
            g.create_dataset("dones", data=np.r_[np.zeros(n - 1), 1].astype(np.int64))
            o = g.create_group("obs")
            for name, width in obs:
                o.create_dataset(name, data=RNG.standard_normal((n, width)).astype(np.float32))
            g.attrs["num_samples"] = n
            total += n
        data.attrs["total"] = total
        data.attrs["env_args"] = json.dumps({"env_name": env_name, "type": 1, "env_kwargs": {}})
        mask = f.create_group("mask")
        mask.create_dataset("train", data=np.array([f"demo_{i}".encode() for i, _ in demo_lengths[:-1]]))
        mask.create_dataset("valid", data=np.array([f"demo_{demo_lengths[-1][0]}".encode()]))


def hdf5_files():
    # demo_10 after demo_2: episodes are ordered by number, as robomimic orders them.
    robomimic_file(os.path.join(OUT, "robomimic_lift.hdf5"), [(0, 12), (1, 9), (2, 15), (10, 7)], 7,
                   [("robot0_eef_pos", 3), ("robot0_gripper_qpos", 2)], "Lift")
    robomimic_file(os.path.join(OUT, "libero_demo.hdf5"), [(0, 10), (1, 8)], 7,
                   [("joint_states", 7), ("gripper_states", 2)], "libero_kitchen")

    lengths = [11, 6, 9]
    with h5py.File(os.path.join(OUT, "maniskill_traj.h5"), "w") as f:
        for i, n in enumerate(lengths):
            g = f.create_group(f"traj_{i}")
            g.create_dataset("actions", data=smooth_actions(n, 8).astype(np.float32))
            g.create_dataset("success", data=np.r_[np.zeros(n - 1, bool), True])
            g.create_dataset("env_states", data=RNG.standard_normal((n + 1, 13)).astype(np.float32))
    meta = {"env_info": {"env_id": "PickCube-v0", "max_episode_steps": 100},
            "episodes": [{"episode_id": i, "elapsed_steps": n, "control_mode": "pd_joint_delta_pos"}
                         for i, n in enumerate(lengths)]}
    with open(os.path.join(OUT, "maniskill_traj.json"), "w") as f:
        json.dump(meta, f, indent=1)

    with h5py.File(os.path.join(OUT, "hdf5_custom.h5"), "w") as f:
        for name, n in (("alpha", 7), ("beta", 6)):
            f.create_dataset(f"episodes/{name}/act", data=RNG.standard_normal((n, 4)).astype(np.float32))
        f.create_dataset("single/actions", data=RNG.integers(-3, 4, size=(6, 3)).astype(np.int32))

    with h5py.File(os.path.join(OUT, "hdf5_wrong_type.hdf5"), "w") as f:
        g = f.create_group("data/demo_0")
        g.create_dataset("actions", data=np.array([b"up", b"down", b"left"]))
        g.attrs["num_samples"] = 3

    with h5py.File(os.path.join(OUT, "hdf5_bad_num_samples.hdf5"), "w") as f:
        g = f.create_group("data/demo_0")
        g.create_dataset("actions", data=smooth_actions(5, 7))
        g.attrs["num_samples"] = 6


# ---------------------------------------------------------------- RLDS (Open X-Embodiment)
def tensor(shape, dtype):
    return {"pythonClassName": "tensorflow_datasets.core.features.tensor_feature.Tensor",
            "tensor": {"shape": {"dimensions": [str(s) for s in shape]} if shape else {},
                       "dtype": dtype, "encoding": "none"}}


def features_json(action_spec):
    image = {"pythonClassName": "tensorflow_datasets.core.features.image_feature.Image",
             "image": {"shape": {"dimensions": ["8", "8", "3"]}, "dtype": "uint8", "encodingFormat": "png"}}
    step = {"action": action_spec, "is_first": tensor([], "bool"), "is_last": tensor([], "bool"),
            "is_terminal": tensor([], "bool"), "reward": tensor([], "float32"), "discount": tensor([], "float32"),
            "language_instruction": {"pythonClassName": "tensorflow_datasets.core.features.text_feature.Text",
                                     "text": {}},
            "observation": {"pythonClassName": "tensorflow_datasets.core.features.features_dict.FeaturesDict",
                            "featuresDict": {"features": {"image": image, "state": tensor([8], "float32")}}}}
    return {"pythonClassName": "tensorflow_datasets.core.features.features_dict.FeaturesDict",
            "featuresDict": {"features": {
                "steps": {"pythonClassName": "tensorflow_datasets.core.features.dataset_feature.Dataset",
                          "sequence": {"feature": {
                              "pythonClassName": "tensorflow_datasets.core.features.features_dict.FeaturesDict",
                              "featuresDict": {"features": step}}, "length": "-1"}},
                "episode_metadata": {
                    "pythonClassName": "tensorflow_datasets.core.features.features_dict.FeaturesDict",
                    "featuresDict": {"features": {"file_path": {
                        "pythonClassName": "tensorflow_datasets.core.features.text_feature.Text", "text": {}}}}}}}}


def rlds_episode(n, action_features, index):
    image = png(RNG.integers(0, 256, size=(8, 8, 3), dtype=np.uint8))
    feats = {
        "steps/is_first": ("int64", [1] + [0] * (n - 1)),
        "steps/is_last": ("int64", [0] * (n - 1) + [1]),
        "steps/is_terminal": ("int64", [0] * (n - 1) + [1]),
        "steps/reward": ("float", [0.0] * (n - 1) + [1.0]),
        "steps/discount": ("float", [1.0] * n),
        "steps/language_instruction": ("bytes", ["pick up the block"] * n),
        "steps/observation/image": ("bytes", [image] * n),
        "steps/observation/state": ("float", RNG.standard_normal(n * 8).astype(np.float32).tolist()),
        "episode_metadata/file_path": ("bytes", [f"/data/episode_{index}.npy"]),
    }
    feats.update(action_features)
    return example(feats)


def rlds_dataset(folder, name, spec, episodes_per_shard, make_action):
    os.makedirs(folder, exist_ok=True)
    with open(os.path.join(folder, "features.json"), "w") as f:
        json.dump(features_json(spec), f, indent=4)
    shards = len(episodes_per_shard)
    info = {"name": name, "version": "0.1.0", "moduleName": "gea_fixture", "splits": [
        {"name": "train", "filepathTemplate": "{DATASET}-{SPLIT}.{FILEFORMAT}-{SHARD_X_OF_Y}",
         "shardLengths": [str(len(s)) for s in episodes_per_shard]}]}
    with open(os.path.join(folder, "dataset_info.json"), "w") as f:
        json.dump(info, f, indent=4)
    expected = []
    index = 0
    for s, lengths in enumerate(episodes_per_shard):
        records = []
        for n in lengths:
            feats, actions = make_action(n)
            records.append(rlds_episode(n, feats, index))
            expected.append(actions)
            index += 1
        write_tfrecord(os.path.join(folder, f"{name}-train.tfrecord-{s:05d}-of-{shards:05d}"), records)
    return expected


def rlds_files():
    def plain(n):
        a = smooth_actions(n, 7).astype(np.float32)
        return {"steps/action": ("float", a.reshape(-1).tolist())}, a

    expected = rlds_dataset(os.path.join(OUT, "openx_toy"), "openx_toy", tensor([7], "float32"), [[5, 3], [4, 6]],
                            plain)
    # The expected actions, for the tests (float32, episodes in shard order).
    np.save(os.path.join(OUT, "openx_toy", "expected_actions.npy"), np.concatenate(expected).astype(np.float32))

    fields = {"base_displacement_vector": ([2], "float32"), "base_displacement_vertical_rotation": ([1], "float32"),
              "gripper_closedness_action": ([1], "float32"), "rotation_delta": ([3], "float32"),
              "terminate_episode": ([3], "int32"), "world_vector": ([3], "float32")}
    spec = {"pythonClassName": "tensorflow_datasets.core.features.features_dict.FeaturesDict",
            "featuresDict": {"features": {k: tensor(s, t) for k, (s, t) in fields.items()}}}

    def fractal(n):
        feats, cols = {}, []
        for k in sorted(fields):
            (size,), dtype = fields[k]
            if dtype == "int32":
                v = RNG.integers(0, 2, size=(n, size))
                feats[f"steps/action/{k}"] = ("int64", v.reshape(-1).tolist())
            else:
                v = RNG.standard_normal((n, size)).astype(np.float32)
                feats[f"steps/action/{k}"] = ("float", v.reshape(-1).tolist())
            cols.append(v.astype(np.float32))
        return feats, np.concatenate(cols, axis=1)

    expected = rlds_dataset(os.path.join(OUT, "openx_dict"), "openx_dict", spec, [[7, 5]], fractal)
    np.save(os.path.join(OUT, "openx_dict", "expected_actions.npy"), np.concatenate(expected).astype(np.float32))

    def wrong(n):
        return {"steps/action": ("int64", [1] * (n * 7))}, None

    rlds_dataset(os.path.join(OUT, "openx_wrong_type"), "openx_wrong_type", tensor([7], "float32"), [[3]], wrong)


# ---------------------------------------------------------------- Android Control
def patch_of(v, extent, count=50):
    """GEA's patch index of a pixel coordinate (the last patch holds the far edge)."""
    return min(int(np.floor(v * count / extent)), count - 1)


def target_text(a, w, h):
    t = a["action_type"]
    if t in ("click", "long_press"):
        return f"{t} {patch_of(a['x'], w)} {patch_of(a['y'], h)}"
    if t == "scroll":
        return f"scroll {a['direction']}"
    if t == "open_app":
        return f'open_app "{a["app_name"]}"'
    if t == "input_text":
        return 'input_text "' + a["text"].replace("\\", "\\\\").replace('"', '\\"') + '"'
    return t


def screen_image(w, h, i):
    """Screen i: blocks of 12 x 8 pixels, so the PNG stays small.
    Pixel (x, y) is RGB ((20 (y // 8) + 40 i) mod 256, 25 (x // 12) mod 256, 200)."""
    y, x = np.mgrid[0:h, 0:w]
    img = np.zeros((h, w, 3), dtype=np.uint8)
    img[..., 0] = (20 * (y // 8) + 40 * i) % 256
    img[..., 1] = (25 * (x // 12)) % 256
    img[..., 2] = 200
    return img


def android_episode(episode_id, size, actions, instructions, goal, typo_goal=False, extra_action=False):
    w, h = size
    n = len(actions) + (0 if extra_action else 1)
    shots = [png(screen_image(w, h, i)) for i in range(n)]
    trees = [f"forest {episode_id} screen {i}".encode() for i in range(n)]
    feats = {
        "episode_id": ("int64", [episode_id]),
        "goal": ("int64", [7]) if typo_goal else ("bytes", [goal]),
        "screenshots": ("bytes", shots),
        "accessibility_trees": ("bytes", trees),
        "screenshot_widths": ("int64", [w] * n),
        "screenshot_heights": ("int64", [h] * n),
        "actions": ("bytes", [json.dumps(a, separators=(",", ":")) for a in actions]),
        "step_instructions": ("bytes", instructions),
    }
    return example(feats)


def android_files():
    episodes = [
        (3001, (108, 240), "Send 'On my way' to Sam on WhatsApp", [
            ({"action_type": "open_app", "app_name": "WhatsApp"}, "Open WhatsApp"),
            ({"action_type": "wait"}, "Wait for the app"),
            ({"action_type": "click", "x": 54, "y": 30}, "Tap the search bar"),
            ({"action_type": "input_text", "text": "Sam"}, "Type Sam"),
            ({"action_type": "click", "x": 107, "y": 239}, "Tap the last corner"),
            ({"action_type": "input_text", "text": "On my \"way\""}, "Type the message"),
            ({"action_type": "navigate_home"}, "Go home"),
        ]),
        (3002, (120, 200), "Find the weather in Paris", [
            ({"action_type": "scroll", "direction": "down"}, "Scroll down"),
            ({"action_type": "long_press", "x": 0, "y": 0}, "Long press the first item"),
            ({"action_type": "navigate_back"}, "Go back"),
            ({"action_type": "scroll", "direction": "left"}, "Scroll left"),
        ]),
        (3003, (108, 240), "Open the clock", [
            ({"action_type": "open_app", "app_name": "Clock"}, "Open Clock"),
        ]),
    ]
    records, expected = [], []
    for eid, size, goal, steps in episodes:
        actions = [a for a, _ in steps]
        records.append(android_episode(eid, size, actions, [i for _, i in steps], goal))
        expected.append({"episode_id": eid, "goal": goal, "width": size[0], "height": size[1],
                         "targets": [target_text(a, *size) for a in actions]})
    write_tfrecord(os.path.join(OUT, "android_control_toy.tfrecord.gz"), records, gzip=True)
    with open(os.path.join(OUT, "android_control_toy_expected.json"), "w") as f:
        json.dump(expected, f, indent=1)

    eid, size, goal, steps = episodes[2]
    bad_type = android_episode(eid, size, [a for a, _ in steps], [i for _, i in steps], goal, typo_goal=True)
    write_tfrecord(os.path.join(OUT, "android_control_wrong_type.tfrecord.gz"), [records[0], bad_type], gzip=True)
    bad_counts = android_episode(eid, size, [a for a, _ in steps], [i for _, i in steps], goal, extra_action=True)
    write_tfrecord(os.path.join(OUT, "android_control_bad_counts.tfrecord.gz"), [bad_counts], gzip=True)
    write_tfrecord(os.path.join(OUT, "android_control_bad_crc.tfrecord.gz"), records, gzip=True,
                   corrupt_data_crc_of=1)


# ---------------------------------------------------------------- statistics
def stats_of(a):
    a = np.asarray(a, dtype=np.float64)
    return {"mean": a.mean(0).tolist(), "std": a.std(0).tolist(), "max": a.max(0).tolist(),
            "min": a.min(0).tolist(), "q01": np.quantile(a, 0.01, axis=0).tolist(),
            "q99": np.quantile(a, 0.99, axis=0).tolist()}


def statistics_files():
    with h5py.File(os.path.join(OUT, "robomimic_lift.hdf5"), "r") as f:
        demos = sorted(f["data"].keys(), key=lambda k: int(k[5:]))
        actions = np.concatenate([f["data"][k]["actions"][()] for k in demos]).astype(np.float32)
    s = stats_of(actions)
    s["mask"] = [True] * (actions.shape[1] - 1) + [False]  # OpenVLA leaves the gripper as it is
    openvla = {"robomimic_lift": {"action": s, "proprio": stats_of(np.zeros((2, 7))),
                                  "num_transitions": int(actions.shape[0]), "num_trajectories": len(demos)}}
    with open(os.path.join(OUT, "openvla_dataset_statistics.json"), "w") as f:
        json.dump(openvla, f, indent=2)

    with h5py.File(os.path.join(OUT, "maniskill_traj.h5"), "r") as f:
        trajs = sorted(f.keys(), key=lambda k: int(k[5:]))
        actions = np.concatenate([f[k]["actions"][()] for k in trajs])
    s = stats_of(actions)
    del s["q01"], s["q99"]  # LeRobot v2's stats.json has no quantiles
    lerobot = {"action": dict(s, count=[int(actions.shape[0])]),
               "observation.state": {"mean": [0.0], "std": [1.0], "max": [1.0], "min": [-1.0], "count": [2]}}
    with open(os.path.join(OUT, "lerobot_stats.json"), "w") as f:
        json.dump(lerobot, f, indent=2)


if __name__ == "__main__":
    hdf5_files()
    rlds_files()
    android_files()
    statistics_files()
    print("wrote the dataset fixtures into", os.path.normpath(OUT))
