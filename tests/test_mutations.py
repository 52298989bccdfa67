"""The mutation check (benchmarks/mutations.py, issue 14.6): every seeded mistake, in the reference or
in the MuJoCo adapter, is caught by the reference's tests or by ``harness check``. Slow (about a
minute and a half): each reference mutation runs pytest in a temporary copy of the project."""

from __future__ import annotations

import pytest

from benchmarks import mutations

pytestmark = pytest.mark.slow


@pytest.mark.parametrize("name", list(mutations.REFERENCE_MUTATIONS))
def test_a_mistake_in_the_reference_fails_its_tests(name):
    outcome = mutations.mutate_reference(name, mutations.REFERENCE_MUTATIONS[name])
    assert outcome.caught, f"{name}: {outcome.how}"


@pytest.mark.parametrize("name", list(mutations.ADAPTER_MUTATIONS))
def test_a_mistake_in_the_mujoco_adapter_fails_harness_check(name, tmp_path):
    outcome = mutations.mutate_adapter(name, mutations.ADAPTER_MUTATIONS[name], tmp_path)
    assert outcome.caught, f"{name}: {outcome.how}"


def test_a_stale_mutation_is_an_error_not_a_pass():
    with pytest.raises(RuntimeError, match="update benchmarks/mutations.py"):
        mutations.mutate_reference("gone", mutations.Edit("reference/model.py", "no such line", ""))
