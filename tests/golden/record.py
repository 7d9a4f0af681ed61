"""Write golden.json from the current code:  python tests/golden/record.py

Run once, on the code before a behaviour-preserving redesign (issue 9).
"""
import json
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
import golden_runs  # noqa: E402


def main():
    doc = {'planner': golden_runs.planner_results()}
    print('planner done', flush=True)
    doc['closed_loop_events'] = golden_runs.closed_loop_events(golden_runs.plans_6000())
    (HERE / 'golden.json').write_text(json.dumps(doc, indent=1, sort_keys=True) + '\n')
    print(f"wrote {HERE / 'golden.json'}: {len(doc['closed_loop_events'])} events")


if __name__ == '__main__':
    main()
