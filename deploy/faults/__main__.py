"""``python -m deploy.faults netns-exec NS MODULE ARGS...``: start a process inside network
namespace ``NS`` (the suite itself is ``circumnav faults``)."""

import sys

from deploy.faults.netns import netns_exec

if sys.argv[1:2] == ["netns-exec"]:
    raise SystemExit(netns_exec(sys.argv[2:]))
print(
    "usage: python -m deploy.faults netns-exec NS MODULE [ARGS...]  "
    "(the suite itself: circumnav faults)",
    file=sys.stderr,
)
raise SystemExit(2)
