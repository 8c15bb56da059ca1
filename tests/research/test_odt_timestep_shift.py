"""research/odt_timestep_shift.py: the shifted timestep tables it evaluates a model with."""

import importlib.util
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[2]
spec = importlib.util.spec_from_file_location("odt_timestep_shift", ROOT / "research" / "odt_timestep_shift.py")
shift_script = importlib.util.module_from_spec(spec)
spec.loader.exec_module(shift_script)


def test_shifted_table_reads_row_t_plus_shift_clipped_to_the_table():
    table = torch.arange(5.0)[:, None] * torch.tensor([[1.0, 10.0]])  # row t = (t, 10 t)
    assert shift_script.shifted_table(table, "2")[:, 0].tolist() == [2, 3, 4, 4, 4]
    assert shift_script.shifted_table(table, "-2")[:, 0].tolist() == [0, 0, 0, 1, 2]
    assert shift_script.shifted_table(table, "0").equal(table)
    const = shift_script.shifted_table(table, "const")
    assert const.tolist() == [[0.0, 0.0]] * 5
    const[0, 0] = 7.0  # a copy, not a view of row 0
    assert table[0, 0] == 0.0
