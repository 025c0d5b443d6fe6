"""``windcomp display``: the cabin display feeds attached to a running graph (see wind_node.display)."""
from wind_node.display.node import add_display_options, main_display


def add_arguments(p):
    add_display_options(p)


main = main_display
