"""Write golden.json from the current code:  python tests/golden/record.py [BAG]

Recorded on the code before issue 9's behaviour-preserving redesign.  A change
of the planning problem made on purpose (issue 10) re-records the planner and
closed-loop entries; the bag counts are kept unless a BAG is given.
"""
import json
import sys
from pathlib import Path

import golden_runs    # this script's own folder is on sys.path

HERE = Path(__file__).resolve().parent


def main():
    old = json.loads((HERE / 'golden.json').read_text()) if (HERE / 'golden.json').exists() else {}
    doc = {'planner': golden_runs.planner_results()}
    print('planner done', flush=True)
    doc['closed_loop_events'] = golden_runs.closed_loop_events(golden_runs.plans_6000())
    if len(sys.argv) > 1:                # a bag of BAG_PROFILE, e.g. from tests/integration's sweep
        doc['bag_counts'] = golden_runs.bag_counts(Path(sys.argv[1]))
    elif 'bag_counts' in old:
        doc['bag_counts'] = old['bag_counts']
    (HERE / 'golden.json').write_text(json.dumps(doc, indent=1, sort_keys=True) + '\n')
    print(f"wrote {HERE / 'golden.json'}: {len(doc['closed_loop_events'])} events")


if __name__ == '__main__':
    main()
