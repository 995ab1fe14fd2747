"""Solaris: bring a viscomelt USD cache into a LOP network. The only LOP module that imports ``hou``.

Either in a Python LOP's code box::

    from viscomelt_houdini import solaris
    solaris.cook(hou.pwd(), "/path/to/out/melt.usd")

which sublayers the cache into the node's active layer, or from a shelf/script,
``solaris.create_sublayer_node(hou.node("/stage"), "/path/to/out/melt.usd")``, which makes a
native Sublayer LOP pointing at it.

Not run: Houdini was not available where this was written (see plugin/houdini/README.md). The
sublayering itself (:mod:`viscomelt_houdini.layers`) is tested with usd-core.
"""

from __future__ import annotations

import hou

from . import layers


def cook(node: hou.LopNode, cache_path: str) -> layers.CacheInfo:
    """Sublayers ``cache_path`` into ``node``'s active layer (a Python LOP) and returns what it holds."""
    try:
        return layers.add_cache_sublayer(node.editableLayer(), cache_path)
    except (OSError, ValueError) as error:
        raise hou.NodeError(str(error)) from error


def create_sublayer_node(parent: hou.Node, cache_path: str, name: str = "viscomelt_cache") -> hou.LopNode:
    """A Sublayer LOP under ``parent`` (a LOP network such as /stage) reading ``cache_path``,
    after checking that the file is a viscomelt cache."""
    info = layers.inspect_cache(cache_path)
    node = parent.createNode("sublayer", name)
    node.parm("filepath1").set(str(info.path.resolve()))
    return node
