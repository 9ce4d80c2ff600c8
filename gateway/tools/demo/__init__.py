"""``quadvote demo``: the paper's section 4 test through the whole gateway, explained.

* :mod:`gateway.tools.demo.paper`: the scenario and the times section 4 gives;
* :mod:`gateway.tools.demo.timeline`: what each step voted and said, and the check of a
  live run against the same frames on a virtual clock;
* :mod:`gateway.tools.demo.calibrate`: what a demo cycle costs here, and the speed it allows;
* :mod:`gateway.tools.demo.reasons`: why a lane is out of the vote, from the role table;
* :mod:`gateway.tools.demo.view`: the live view (stderr), laid out for the terminal's width;
* :mod:`gateway.tools.demo.summary`: the summary (stdout), told as section 4 tells it.

The command itself (threads, buses, terminal) is :mod:`gateway.cli.demo`.
"""
