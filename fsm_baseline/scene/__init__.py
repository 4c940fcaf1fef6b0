"""Scene analysis: the ego on its route, the objects around it, the events ahead."""
