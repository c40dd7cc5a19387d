"""Task and Level: shapes are validated and errors name the task."""

import numpy as np
import pytest

from hompc import Level, Task, TaskError
from hompc.task import as_levels


def test_task_infers_n_and_fills_missing_part():
    """A task with only equalities gets a zero-row inequality part of the same width."""
    t = Task(A=np.ones((2, 3)), b=[1, 2], name="eq only")
    assert t.n == 3 and t.n_eq == 2 and t.n_ineq == 0
    assert t.C.shape == (0, 3) and t.d.shape == (0,)


def test_task_accepts_column_vectors_for_b_and_d():
    """b and d given as (m, 1) columns are flattened."""
    t = Task(A=np.eye(2), b=np.array([[1.0], [2.0]]), C=np.eye(2), d=np.zeros((2, 1)))
    assert t.b.shape == (2,) and t.d.shape == (2,)


@pytest.mark.parametrize(
    "kwargs, fragment",
    [
        (dict(A=np.eye(2)), "b is missing"),
        (dict(C=np.eye(2)), "d is missing"),
        (dict(d=np.ones(2)), "C is missing"),
        (dict(A=np.eye(2), b=np.ones(3)), "A has shape (2, 2) but b has shape (3,)"),
        (dict(C=np.ones((3, 2)), d=np.ones(2)), "C has shape (3, 2) but d has shape (2,)"),
        (dict(A=np.ones(3), b=np.ones(3)), "A must be a 2-D matrix"),
        (dict(A=np.eye(2), b=np.ones(2), C=np.eye(3), d=np.ones(3)), "disagree on the number of columns"),
        (dict(A=np.array([[np.nan, 1.0]]), b=[0.0]), "NaN or infinite"),
        (dict(C=np.eye(2), d=[0.0, np.inf]), "d (shape (2,)) has 1 NaN or infinite"),
        (dict(), "is empty"),
    ],
)
def test_malformed_task_raises_value_error_naming_task_and_shapes(kwargs, fragment):
    """Every malformed task is a ValueError whose message names the task and the shapes."""
    with pytest.raises(ValueError) as info:
        Task(name="bad task", **kwargs)
    assert isinstance(info.value, TaskError)
    assert "'bad task'" in str(info.value)
    assert fragment in str(info.value)


def test_zero_row_task_needs_n_only_when_shapes_cannot_tell():
    """A task with zero rows is allowed; its width comes from the matrices or from n."""
    assert Task(A=np.zeros((0, 4)), b=np.zeros(0)).n == 4
    with pytest.raises(TaskError, match="cannot infer the number of variables"):
        Task(A=np.zeros((0, 0)), b=np.zeros(0), name="blank")
    assert Task(A=np.zeros((0, 0)), b=np.zeros(0), n=3).n == 3


def test_task_arrays_are_read_only():
    """Tasks are values: their arrays cannot be changed after construction."""
    t = Task(A=np.eye(2), b=np.zeros(2))
    with pytest.raises(ValueError):
        t.A[0, 0] = 5.0


def test_level_stacks_weighted_rows():
    """A level scales each task's rows by its weight and stacks them in order."""
    t1 = Task(A=np.eye(2), b=[1.0, 2.0], name="a")
    t2 = Task(C=np.ones((1, 2)), d=[3.0], name="b")
    s = Level((t1, t2), weights=(2.0, 0.5)).stacked()
    np.testing.assert_allclose(s.A, 2 * np.eye(2))
    np.testing.assert_allclose(s.b, [2.0, 4.0])
    np.testing.assert_allclose(s.C, 0.5 * np.ones((1, 2)))
    np.testing.assert_allclose(s.d, [1.5])
    assert s.name == "a+b"


@pytest.mark.parametrize(
    "levels, fragment",
    [
        ([], "no levels given"),
        ([[]], "level 0 is an empty list"),
        ([Task(A=np.eye(2), b=[0, 0], name="two"), Task(A=np.eye(3), b=[0, 0, 0], name="three")], "level 1"),
        ([[Task(A=np.eye(2), b=[0, 0], name="p"), Task(A=np.eye(3), b=[0, 0, 0], name="q")]], "disagree"),
        ([np.eye(2)], "expected a Task"),
    ],
)
def test_bad_hierarchy_is_rejected_with_level_index(levels, fragment):
    """Empty or inconsistent hierarchies raise TaskError naming the level."""
    with pytest.raises(TaskError, match=fragment):
        as_levels(levels)


def test_level_rejects_bad_weights():
    """Level weights must be positive and finite, one per task."""
    t = Task(A=np.eye(2), b=[0, 0], name="t")
    with pytest.raises(TaskError, match="weight"):
        Level((t,), weights=(0.0,))
    with pytest.raises(TaskError, match="2 weights"):
        Level((t,), weights=(1.0, 2.0))
