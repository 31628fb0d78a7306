"""moves_away: the free moves that end farthest from the partner, in a fixed order."""
from dizco_envs.overcooked.constants import Action
from dizco_envs.overcooked.layouts import layout_from_grid, load_layout
from dizco_envs.overcooked.navigation import moves_away


def test_only_the_farthest_free_moves_in_move_order():
    # An open floor, the partner north of the player: south, east and west all end two steps away.
    lay = layout_from_grid("open", ["XXXPXXX", "X  2  X", "D     S", "X  1  X", "XXXOXXX"], [["onion"] * 3])
    assert moves_away(lay, lay.cell(2, 2), lay.cell(2, 1)) == [int(Action.SOUTH), int(Action.EAST),
                                                               int(Action.WEST)]
    # The partner diagonally north-east: north and east end one step from it, south and west three.
    assert moves_away(lay, lay.cell(2, 2), lay.cell(3, 1)) == [int(Action.SOUTH), int(Action.WEST)]

def test_walls_and_the_partner_leave_what_is_left_or_nothing():
    lay = load_layout("multi_strategy")
    # Multi-strategy's left corridor: north and west are counters, south is the partner.
    assert moves_away(lay, lay.cell(1, 1), lay.cell(1, 2)) == [int(Action.EAST)]
    dead_end = layout_from_grid("dead_end", ["XXXXX", "XX XX", "D 2 S", "X1  X", "XXPOX"], [["onion"] * 3])
    assert moves_away(dead_end, dead_end.cell(2, 1), dead_end.cell(2, 2)) == []
