"""``python -m lightloop.scenario``: rewrite what is written from the table of the paper's
experiments (``scenario/paper.py``): the scenario files ``demo/scenarios/<key>.toml`` and
the table in docs/demo.md. Run it after changing the table; tests/scenario/test_paper.py
fails until you do.
"""

from .paper import SCENARIO_DIR, write_doc_table, write_scenarios

if __name__ == "__main__":
    written = write_scenarios(SCENARIO_DIR)
    print(f"wrote {len(written)} scenario files into {SCENARIO_DIR}")
    print(f"wrote the table in {write_doc_table()}")
