"""Controllers against the bench, from outside: a client, three controllers, a leaderboard.

* ``client`` -- a small httpx client of the bench's (BOPTEST-style) HTTP API; it needs no
  lightloop, so it can be copied beside anyone's controller;
* ``controllers`` -- the paper's law as an external client, a PI daylight-harvesting
  dimmer per fixture, and on/off with a deadband;
* ``runner`` -- one controller through one test case, BOPTEST's loop;
* ``server`` -- ``lightloop serve`` as a child process on a free loopback port;
* ``leaderboard`` / ``cli`` -- ``lightloop bench`` and its report page.

Imports ``bundle``, ``controller`` and ``serve`` (for the law's arithmetic and the point
names), nothing above. See docs/serve.md.
"""
