"""What a run leaves behind: the :class:`~pmform.output.result.Result` and its metrics, the
output folders and their rules (:mod:`~pmform.output.folders`), plots, frames and video.

May import: :mod:`pmform.core`, :mod:`pmform.scenario`, :mod:`pmform.errors`, Matplotlib and
Pillow; never the simulation (:mod:`pmform.sim`): pictures are drawn from saved arrays.
"""
