"""Every safetensors file seqrl writes has its header in one order: identical tensors and metadata
give identical bytes (in any process, whatever the dict order), so git stores one copy."""

import hashlib
import subprocess
import sys

import numpy as np
import torch
from safetensors import safe_open

from seqrl.utils.io import safetensors_bytes, save_safetensors

SCRIPT = """
import hashlib
import numpy as np
from seqrl.utils.io import safetensors_bytes
for order in (range(12), reversed(range(12)), range(12)):
    meta = {f"key{i}": str(i) for i in order}
    data = safetensors_bytes({"w": np.arange(6, dtype=np.float32).reshape(2, 3), "b": np.ones(5, np.float16)}, meta)
    print(hashlib.sha256(data).hexdigest())
"""


def test_same_tensors_same_bytes_in_every_process():
    out = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True, check=True, timeout=120)
    digests = set(out.stdout.split())
    meta = {f"key{i}": str(i) for i in range(12)}
    here = safetensors_bytes({"b": np.ones(5, np.float16), "w": np.arange(6, dtype=np.float32).reshape(2, 3)}, meta)
    assert digests == {hashlib.sha256(here).hexdigest()}


def test_the_rewritten_file_loads_as_written(tmp_path):
    tensors = {"layers.0.weight": torch.randn(4, 3), "layers.0.bias": torch.randn(4).half(), "step": torch.tensor([7])}
    meta = {"level": '"medium"', "step": "7", "env_id": '"Hopper-v5"'}
    path = tmp_path / "actor.safetensors"
    save_safetensors(path, tensors, meta)
    raw = path.read_bytes()
    header_size = int.from_bytes(raw[:8], "little")
    assert (8 + header_size) % 8 == 0 and raw[8:9] == b"{"
    assert raw[8:8 + header_size].rstrip().endswith(b"}")
    with safe_open(str(path), framework="pt") as f:
        assert f.metadata() == meta
        for key, value in tensors.items():
            assert torch.equal(f.get_tensor(key), value), key
