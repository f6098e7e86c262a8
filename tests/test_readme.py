"""README.md's printed blocks are what the commands print now (docs/make_readme_blocks.py)."""

import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _blocks_module():
    spec = importlib.util.spec_from_file_location("make_readme_blocks",
                                                  ROOT / "docs" / "make_readme_blocks.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


blocks = _blocks_module()


@pytest.mark.realdata
@pytest.mark.parametrize("name", sorted(blocks.BLOCKS))
def test_readme_block_is_what_the_commands_print(shared_data, name):
    """Run the block's commands as the generator does; only run times and paths may differ."""
    want = blocks.normalise_times(blocks.generate(name, shared_data))
    have = blocks.normalise_times(blocks.readme_block(name))
    assert have == want, (f"README.md's block {name!r} is stale: run "
                          f"'python docs/make_readme_blocks.py' and commit README.md")


def test_normalise_times_keeps_everything_but_run_times():
    text = "400 iterations in 8.9 s, stopped; duration: 591 s (9.8 min); in 12 ms"
    assert blocks.normalise_times(text) == ("400 iterations in <time>, stopped; duration: 591 s "
                                            "(9.8 min); in <time>")
    assert blocks.normalise_times("[  12.5 s] fitting\nx [1 s]") == "[<time>] fitting\nx [1 s]"


def test_every_block_has_its_markers():
    for name in blocks.BLOCKS:
        blocks.readme_block(name)  # raises KeyError without its markers
