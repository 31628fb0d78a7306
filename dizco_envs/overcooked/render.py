"""Pictures of a kitchen: an RGB frame for people watching or playing, and a text grid for logs.

Everything is drawn procedurally. Sprites are drawn once per tile size with PIL on a supersampled
canvas (so edges come out anti-aliased when shrunk) and cached as premultiplied float arrays; a frame
is the cached static background plus a handful of alpha blits, well under 5 ms, for live play.
"""
from __future__ import annotations

import functools
from typing import NamedTuple

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from .constants import MAX_INGREDIENTS, NUM_PLAYERS, TERRAIN_CHARS, Direction, Obj, Terrain
from .layouts import Layout
from .state import EngineState

RGB = tuple[int, int, int]

# Colours, as (fill, darker edge) pairs where a thing has an outline.
FLOOR_COLORS: tuple[RGB, RGB] = ((226, 214, 190), (216, 203, 178))   # checkerboard, so steps can be counted
FLOOR_GROUT: RGB = (190, 176, 150)
WOOD, WOOD_LIGHT, WOOD_DARK = (184, 128, 72), (208, 154, 96), (116, 76, 40)
CRATE_WOOD, CRATE_INSIDE = (150, 98, 50), (70, 44, 22)
POT_BODY, POT_RIM, POT_INSIDE = (70, 72, 78), (160, 162, 170), (36, 37, 42)
ONION, ONION_DARK = (238, 192, 80), (150, 100, 36)
TOMATO, TOMATO_DARK, TOMATO_SHINE = (222, 50, 40), (140, 24, 20), (250, 140, 120)
LEAF: RGB = (60, 150, 56)
PLATE, PLATE_RIM = (248, 248, 248), (176, 178, 188)
SOUP_ONION, SOUP_TOMATO = (240, 146, 36), (206, 58, 30)   # onion soup orange, tomato soup red; mixes blend
SERVING, SERVING_DARK, SERVING_ARROW = (128, 132, 140), (84, 88, 96), (255, 214, 60)
PLAYER_COLORS: tuple[RGB, ...] = ((40, 100, 224), (36, 168, 64))    # player 0 blue, player 1 green
PLAYER_DARK: tuple[RGB, ...] = ((20, 50, 130), (18, 92, 32))
SKIN, NOSE, HAIR = (246, 204, 168), (226, 150, 120), (96, 60, 36)
HAT, HAT_SHADE = (255, 255, 255), (196, 198, 210)
INK: RGB = (36, 28, 24)
PROGRESS_BACK, PROGRESS_COOKING, READY_GREEN = (40, 40, 40), (250, 170, 40), (40, 200, 70)
STATUS_BACK, STATUS_TEXT = (44, 44, 52), (240, 240, 240)
SHADOW = (0, 0, 0, 60)

SUPERSAMPLE = 4            # sprites are drawn this many times larger, then box-filtered down
ITEM_SCALE = 0.8           # an item on a counter, relative to the tile
HELD_SCALE = 0.55          # an item in a chef's hands
HELD_AT = {Direction.NORTH: (0.5, 0.7), Direction.SOUTH: (0.5, 0.74),   # tile units, toward the facing side
           Direction.EAST: (0.8, 0.66), Direction.WEST: (0.2, 0.66)}
POT_CENTER, POT_RADIUS, POT_INNER = (0.5, 0.44), 0.36, 0.27
ING_SLOTS = {1: ((0.5, 0.44),), 2: ((0.41, 0.44), (0.59, 0.44)), 3: ((0.4, 0.38), (0.6, 0.38), (0.5, 0.54))}
TURN = {Direction.EAST: lambda x, y: (x, y), Direction.WEST: lambda x, y: (1 - x, y),   # turns a shape drawn
        Direction.SOUTH: lambda x, y: (y, x), Direction.NORTH: lambda x, y: (y, 1 - x)}  # pointing east
ARROWS = "↑↓→←"             # indexed by Direction
ANSI_INGREDIENT = {Obj.ONION: "ø", Obj.TOMATO: "†"}
ANSI_HELD = {Obj.ONION: "o", Obj.TOMATO: "t", Obj.DISH: "d", Obj.SOUP: "s"}


# color: (h, w, 3) float32 premultiplied by alpha; alpha: (h, w, 1) float32 in [0, 1].
_Sprite = NamedTuple("_Sprite", [("color", np.ndarray), ("alpha", np.ndarray)])


class _Pen:
    """Draws in tile units (0..1, optionally shrunk about the centre) on a supersampled RGBA canvas,
    so each drawing routine is written once and is sharp at every tile size."""

    def __init__(self, tile: int, scale: float = 1.0):
        self.tile, self.scale, self.n = tile, scale, tile * SUPERSAMPLE
        self.img = Image.new("RGBA", (self.n, self.n), (0, 0, 0, 0))
        self.d = ImageDraw.Draw(self.img)

    def _u(self, v: float) -> float:
        return (0.5 + (v - 0.5) * self.scale) * self.n

    def _w(self, w: float) -> int:
        return max(1, round(w * self.scale * self.n)) if w > 0 else 0

    def rect(self, x0, y0, x1, y1, fill, outline=None, width=0.0, radius=0.0) -> None:
        self.d.rounded_rectangle([self._u(v) for v in (x0, y0, x1, y1)], radius=radius * self.scale * self.n,
                                 fill=fill, outline=outline, width=self._w(width))

    def ellipse(self, x0, y0, x1, y1, fill, outline=None, width=0.0) -> None:
        self.d.ellipse([self._u(v) for v in (x0, y0, x1, y1)], fill=fill, outline=outline, width=self._w(width))

    def circle(self, cx, cy, r, fill, outline=None, width=0.0) -> None:
        self.ellipse(cx - r, cy - r, cx + r, cy + r, fill, outline, width)

    def poly(self, pts, fill, outline=None) -> None:
        self.d.polygon([(self._u(x), self._u(y)) for x, y in pts], fill=fill, outline=outline)

    def line(self, pts, fill, width) -> None:
        self.d.line([(self._u(x), self._u(y)) for x, y in pts], fill=fill, width=self._w(width), joint="curve")

    def sprite(self) -> _Sprite:
        return _to_sprite(self.img.resize((self.tile, self.tile), Image.Resampling.BOX))


def _to_sprite(img: Image.Image) -> _Sprite:
    a = np.asarray(img.convert("RGBA"), dtype=np.float32)
    return _Sprite(color=a[..., :3] * (a[..., 3:] / 255.0), alpha=a[..., 3:] / 255.0)


def _blit(canvas: np.ndarray, sp: _Sprite, x: int, y: int) -> None:
    """Alpha-composite ``sp`` onto ``canvas`` with its top-left at pixel (x, y), clipped to the canvas."""
    h, w = sp.alpha.shape[:2]
    x0, y0, x1, y1 = max(x, 0), max(y, 0), min(x + w, canvas.shape[1]), min(y + h, canvas.shape[0])
    if x0 >= x1 or y0 >= y1:
        return
    region = canvas[y0:y1, x0:x1]
    region *= 1.0 - sp.alpha[y0 - y:y1 - y, x0 - x:x1 - x]
    region += sp.color[y0 - y:y1 - y, x0 - x:x1 - x]


def _counts(slots: tuple[int, ...]) -> tuple[int, int]:
    return slots.count(Obj.ONION), slots.count(Obj.TOMATO)


def _soup_color(onions: int, tomatoes: int) -> RGB:
    f = tomatoes / max(onions + tomatoes, 1)
    return tuple(round(o + (t - o) * f) for o, t in zip(SOUP_ONION, SOUP_TOMATO))


# Food and tableware are drawn about a centre with a radius, so crates, pots, hands and icons share them.
def _onion(p: _Pen, cx: float, cy: float, r: float) -> None:
    p.poly([(cx - r * 0.3, cy - r * 0.7), (cx, cy - r * 1.35), (cx + r * 0.3, cy - r * 0.7)], ONION_DARK)
    p.circle(cx, cy, r, ONION, ONION_DARK, r * 0.14)
    for side in (-1, 1):
        p.line([(cx, cy - r * 0.8), (cx + side * r * 0.3, cy + r * 0.5)], ONION_DARK, r * 0.09)


def _tomato(p: _Pen, cx: float, cy: float, r: float) -> None:
    p.circle(cx, cy, r, TOMATO, TOMATO_DARK, r * 0.14)
    p.circle(cx - r * 0.35, cy - r * 0.3, r * 0.22, TOMATO_SHINE)
    star = [(cx + r * (0.55 if k % 2 == 0 else 0.2) * np.cos(a), cy - r * 0.75 + r * (0.55 if k % 2 == 0 else 0.2)
             * np.sin(a) * 0.6) for k, a in enumerate(np.linspace(0, 2 * np.pi, 10, endpoint=False))]
    p.poly(star, LEAF)


def _ingredient(p: _Pen, code: int, cx: float, cy: float, r: float) -> None:
    (_onion if code == Obj.ONION else _tomato)(p, cx, cy, r)


def _plate(p: _Pen, cx: float, cy: float, r: float) -> None:
    p.circle(cx, cy, r, PLATE, PLATE_RIM, r * 0.1)
    p.circle(cx, cy, r * 0.66, None, PLATE_RIM, r * 0.06)


def _soup(p: _Pen, cx: float, cy: float, r: float, onions: int, tomatoes: int) -> None:
    _plate(p, cx, cy, r)
    p.circle(cx, cy, r * 0.62, _soup_color(onions, tomatoes))
    codes = [Obj.ONION] * onions + [Obj.TOMATO] * tomatoes
    for k, code in enumerate(codes):
        a = 2 * np.pi * k / max(len(codes), 1) - np.pi / 2
        p.circle(cx + 0.3 * r * np.cos(a), cy + 0.3 * r * np.sin(a), r * 0.16,
                 ONION if code == Obj.ONION else TOMATO, INK, r * 0.04)


@functools.lru_cache(maxsize=256)
def _item_sprite(code: int, tile: int, scale: float, onions: int = 0, tomatoes: int = 0) -> _Sprite:
    """One loose object (on a counter, in a hand, or as an order icon), centred in a tile-sized sprite."""
    p = _Pen(tile, scale)
    p.ellipse(0.22, 0.62, 0.82, 0.86, SHADOW)
    if code == Obj.DISH:
        _plate(p, 0.5, 0.5, 0.32)
    elif code == Obj.SOUP:
        _soup(p, 0.5, 0.5, 0.34, onions, tomatoes)
    else:
        _ingredient(p, code, 0.5, 0.53, 0.27)
    return p.sprite()


def _counter(p: _Pen) -> None:
    p.rect(0, 0, 1, 1, WOOD_DARK)
    p.rect(0.03, 0.03, 0.97, 0.9, WOOD)
    for y in (0.3, 0.6):
        p.line([(0.03, y), (0.97, y)], WOOD_DARK, 0.025)
    p.line([(0.03, 0.05), (0.97, 0.05)], WOOD_LIGHT, 0.04)
    for x, y in ((0.3, 0.17), (0.7, 0.45), (0.4, 0.75)):
        p.line([(x, y), (x + 0.14, y)], WOOD_LIGHT, 0.02)


def _crate(p: _Pen, code: int) -> None:
    _counter(p)
    p.rect(0.08, 0.1, 0.92, 0.88, CRATE_INSIDE, CRATE_WOOD, 0.07, 0.05)
    for cx, cy in ((0.32, 0.36), (0.68, 0.36), (0.5, 0.56), (0.3, 0.66), (0.7, 0.66)):
        _ingredient(p, code, cx, cy, 0.16)
    p.rect(0.08, 0.74, 0.92, 0.88, CRATE_WOOD, WOOD_DARK, 0.04)   # the crate's front slat


def _dish_stack(p: _Pen) -> None:
    _counter(p)
    for y in (0.66, 0.57, 0.48, 0.39):   # the stack, bottom plate first
        p.ellipse(0.16, y - 0.16, 0.84, y + 0.16, PLATE, PLATE_RIM, 0.03)
    p.ellipse(0.3, 0.3, 0.7, 0.5, None, PLATE_RIM, 0.025)


def _serving(p: _Pen, out: Direction) -> None:
    p.rect(0, 0, 1, 1, SERVING_DARK)
    p.rect(0.06, 0.06, 0.94, 0.94, SERVING, SERVING_DARK, 0.03, 0.08)
    arrow = [(0.2, 0.42), (0.55, 0.42), (0.55, 0.26), (0.84, 0.5), (0.55, 0.74), (0.55, 0.58), (0.2, 0.58)]
    p.poly([TURN[out](x, y) for x, y in arrow], SERVING_ARROW, INK)


def _pot_base(p: _Pen) -> None:
    _counter(p)
    (cx, cy), r = POT_CENTER, POT_RADIUS
    p.ellipse(cx - r, cy - r + 0.06, cx + r, cy + r + 0.06, SHADOW)
    for side in (-1, 1):
        p.rect(cx + side * r - 0.08, cy - 0.05, cx + side * r + 0.08, cy + 0.05, POT_BODY, INK, 0.02, 0.03)
    p.circle(cx, cy, r, POT_BODY, INK, 0.025)
    p.circle(cx, cy, r - 0.04, POT_RIM)
    p.circle(cx, cy, POT_INNER, POT_INSIDE)


@functools.lru_cache(maxsize=64)
def _terrain_sprite(kind: int, tile: int, variant: int) -> _Sprite:
    """One static tile; ``variant`` is the floor's checker parity or the serving arrow's direction."""
    p = _Pen(tile)
    if kind == Terrain.FLOOR:
        p.rect(0, 0, 1, 1, FLOOR_GROUT)
        p.rect(0.03, 0.03, 1, 1, FLOOR_COLORS[variant])
    else:
        {Terrain.POT: _pot_base, Terrain.DISH_DISPENSER: _dish_stack, Terrain.COUNTER: _counter,
         Terrain.ONION_DISPENSER: lambda q: _crate(q, Obj.ONION),
         Terrain.TOMATO_DISPENSER: lambda q: _crate(q, Obj.TOMATO),
         Terrain.SERVING: lambda q: _serving(q, Direction(variant))}[Terrain(kind)](p)
    return p.sprite()


def _tile_variant(layout: Layout, cell: int) -> int:
    """The floor's checker parity; for a serving window the direction pointing away from the floor
    beside it, since soup leaves the kitchen."""
    x, y = layout.xy(cell)
    if layout.terrain[cell] == Terrain.SERVING:
        for d, opposite in zip(Direction, (Direction.SOUTH, Direction.NORTH, Direction.WEST, Direction.EAST)):
            if layout.terrain[layout.facing_cell[cell, d]] == Terrain.FLOOR:
                return int(opposite)
        return int(Direction.EAST)
    return (x + y) % 2 if layout.terrain[cell] == Terrain.FLOOR else 0


def _status_height(tile: int) -> int:
    return max(14, round(tile * 0.75))


@functools.lru_cache(maxsize=16)
def _background(layout: Layout, tile: int) -> np.ndarray:
    """The static picture (terrain plus an empty status bar), float32, read-only; frames copy it."""
    h, w = layout.height * tile, layout.width * tile
    canvas = np.zeros((h + _status_height(tile), w, 3), np.float32)
    canvas[h:] = STATUS_BACK
    for cell in range(layout.num_cells):
        x, y = layout.xy(cell)
        _blit(canvas, _terrain_sprite(int(layout.terrain[cell]), tile, _tile_variant(layout, cell)), x * tile, y * tile)
    for k, (no, nt) in enumerate(reversed(layout.orders)):   # wanted recipes, right-aligned on the bar
        size = _status_height(tile)
        if w - (k + 1) * size < w // 2:
            break
        _blit(canvas, _item_sprite(Obj.SOUP, size, 0.95, no, nt), w - (k + 1) * size, h)
    canvas.setflags(write=False)
    return canvas


@functools.lru_cache(maxsize=256)
def _pot_sprite(tile: int, slots: tuple[int, ...], phase: int) -> _Sprite:
    """What is in a pot: 0 idle (loose ingredients), 1 cooking (soup with them in it), 2 ready (plus a tick)."""
    p = _Pen(tile)
    codes = [c for c in slots if c]
    (cx, cy) = POT_CENTER
    if phase and codes:
        colour = _soup_color(*_counts(tuple(codes)))
        p.circle(cx, cy, POT_INNER, colour if phase == 2 else tuple(round(v * 0.8) for v in colour))
    for code, (x, y) in zip(codes, ING_SLOTS.get(len(codes), ())):
        _ingredient(p, code, x, y, 0.085 if phase else 0.1)
    if phase == 2:
        p.circle(0.8, 0.2, 0.17, READY_GREEN, INK, 0.025)
        p.line([(0.72, 0.2), (0.78, 0.27), (0.89, 0.13)], HAT, 0.05)
    return p.sprite()


def _chef_body(p: _Pen, player: int, facing: Direction) -> None:
    color, dark = PLAYER_COLORS[player], PLAYER_DARK[player]
    p.ellipse(0.2, 0.8, 0.8, 0.96, SHADOW)
    p.rect(0.24, 0.55, 0.76, 0.92, color, dark, 0.03, 0.14)
    p.rect(0.42, 0.58, 0.58, 0.9, tuple(min(255, v + 60) for v in color))   # jacket buttons strip
    p.circle(0.5, 0.44, 0.16, HAIR if facing == Direction.NORTH else SKIN, INK, 0.02)
    if facing == Direction.SOUTH:
        for ex in (0.44, 0.56):
            p.circle(ex, 0.45, 0.022, INK)
        p.circle(0.5, 0.5, 0.025, NOSE)
    elif facing in (Direction.EAST, Direction.WEST):
        s = 1 if facing == Direction.EAST else -1
        p.circle(0.5 + s * 0.07, 0.44, 0.022, INK)
        p.poly([(0.5 + s * 0.14, 0.44), (0.5 + s * 0.22, 0.5), (0.5 + s * 0.13, 0.52)], SKIN, INK)
    p.rect(0.35, 0.25, 0.65, 0.33, HAT, HAT_SHADE, 0.015, 0.02)        # the toque: band and puffs
    for px in (0.39, 0.61, 0.5):
        p.circle(px, 0.2, 0.1, HAT, HAT_SHADE, 0.015)
    p.poly([TURN[facing](x, y) for x, y in ((1.0, 0.5), (0.87, 0.37), (0.87, 0.63))], dark, INK)   # facing mark


@functools.lru_cache(maxsize=64)
def _chef_sprite(player: int, facing: int, tile: int, hands: bool) -> _Sprite:
    """A chef seen from the front, hat on; ``hands`` is the layer drawn over a held item."""
    p, (hx, hy) = _Pen(tile), HELD_AT[Direction(facing)]
    if hands:
        for dx in (-0.13, 0.13) if facing in (Direction.NORTH, Direction.SOUTH) else (0.0,):
            p.circle(hx + dx, hy + 0.05, 0.05, SKIN, INK, 0.015)
    else:
        _chef_body(p, player, Direction(facing))
    return p.sprite()


@functools.lru_cache(maxsize=8)
def _font(px: int) -> ImageFont.ImageFont | ImageFont.FreeTypeFont:
    return ImageFont.load_default(size=px)   # Pillow >= 10.1; without FreeType it is a fixed bitmap font


@functools.lru_cache(maxsize=1024)
def _text_sprite(text: str, px: int, color: RGB = STATUS_TEXT) -> _Sprite:
    """A label with a dark outline so it reads on any background."""
    font, sw = _font(px), max(1, px // 8)
    left, top, right, bottom = ImageDraw.Draw(Image.new("L", (1, 1))).textbbox((0, 0), text, font=font, stroke_width=sw)
    img = Image.new("RGBA", (right - left, max(bottom, px + 2 * sw) - top), (0, 0, 0, 0))
    ImageDraw.Draw(img).text((-left, -top), text, font=font, fill=color, stroke_width=sw, stroke_fill=INK)
    return _to_sprite(img)


def _draw_pot(canvas: np.ndarray, layout: Layout, x: int, y: int, tile: int, slots: tuple[int, ...],
              tick: int) -> None:
    phase = 0 if tick < 0 else 2 if tick >= layout.cook_time else 1
    _blit(canvas, _pot_sprite(tile, slots, phase), x, y)
    if phase == 0:
        return
    x0, x1 = x + round(tile * 0.12), x + round(tile * 0.88)
    y0, y1 = y + round(tile * 0.86), y + max(round(tile * 0.97), round(tile * 0.86) + 2)
    canvas[y0:y1, x0:x1] = PROGRESS_BACK
    filled = x0 + 1 + round((x1 - x0 - 2) * min(tick, layout.cook_time) / max(layout.cook_time, 1))
    canvas[y0 + 1:y1 - 1, x0 + 1:filled] = READY_GREEN if phase == 2 else PROGRESS_COOKING
    if phase == 1:   # ticks remaining, centred on the soup
        label = _text_sprite(str(layout.cook_time - tick), max(8, round(tile * 0.36)))
        h, w = label.alpha.shape[:2]
        _blit(canvas, label, x + round(tile * POT_CENTER[0]) - w // 2, y + round(tile * POT_CENTER[1]) - h // 2)


def render_rgb(layout: Layout, s: EngineState, index: int = 0, tile: int = 32, *, score: int | None = None,
               time_left: int | None = None) -> np.ndarray:
    """Kitchen ``index`` of ``s`` as an (H, W, 3) uint8 image: the grid, then a status bar (score and
    time left when given, otherwise the timestep; the wanted recipes on the right)."""
    if tile < 8:
        raise ValueError(f"tile must be at least 8 pixels, got {tile}")
    canvas = _background(layout, tile).copy()
    for cell in np.flatnonzero(s.obj[index]):
        x, y = layout.xy(cell)
        slots = tuple(int(v) for v in s.ings[index, cell])
        if layout.terrain[cell] == Terrain.POT:
            _draw_pot(canvas, layout, x * tile, y * tile, tile, slots, int(s.tick[index, cell]))
        else:
            _blit(canvas, _item_sprite(int(s.obj[index, cell]), tile, ITEM_SCALE, *_counts(slots)), x * tile, y * tile)
    for p in range(NUM_PLAYERS):
        x, y = layout.xy(s.pos[index, p])
        facing, held = int(s.facing[index, p]), int(s.held[index, p])
        _blit(canvas, _chef_sprite(p, facing, tile, False), x * tile, y * tile)
        if held != Obj.NONE:   # drawn between the body and the hands, so the chef holds it
            hx, hy = HELD_AT[Direction(facing)]
            sp = _item_sprite(held, tile, HELD_SCALE, *_counts(tuple(int(v) for v in s.held_ings[index, p])))
            _blit(canvas, sp, x * tile + round((hx - 0.5) * tile), y * tile + round((hy - 0.5) * tile))
        _blit(canvas, _chef_sprite(p, facing, tile, True), x * tile, y * tile)
    parts = [f"Score {score}" if score is not None else "", f"Time {time_left}" if time_left is not None else ""]
    text = "   ".join(t for t in parts if t) or f"Step {int(s.timestep[index])}"
    bar_h = _status_height(tile)
    label = _text_sprite(text, max(8, round(bar_h * 0.6)))
    _blit(canvas, label, max(2, tile // 8), layout.height * tile + (bar_h - label.alpha.shape[0]) // 2)
    return np.clip(canvas + 0.5, 0, 255).astype(np.uint8)


def _ansi_cell(layout: Layout, s: EngineState, index: int, cell: int, players: dict[int, int]) -> str:
    """The text of one grid square: a player if one stands there, else terrain plus what lies on it."""
    if cell in players:
        p = players[cell]
        return ARROWS[int(s.facing[index, p])] + str(p) + ANSI_HELD.get(int(s.held[index, p]), "")
    text, code, tick = TERRAIN_CHARS[layout.terrain[cell]], int(s.obj[index, cell]), int(s.tick[index, cell])
    if code != Obj.SOUP:
        return text + ANSI_HELD.get(code, "")
    body = "".join(ANSI_INGREDIENT[c] for c in s.ings[index, cell] if c)
    state = "✓" if tick >= layout.cook_time else str(layout.cook_time - tick) if tick >= 0 else ""
    return text + "{" + body + state + "}"


def render_ansi(layout: Layout, s: EngineState, index: int = 0) -> str:
    """Kitchen ``index`` as text, one fixed-width cell per grid square so columns line up in logs.

    Players are ``<arrow><index><held>`` (o onion, t tomato, d dish, s soup); a soup is
    ``{ingredients remaining}`` with ø onion, † tomato, and ✓ once ready (on a pot or a counter).
    """
    width = 3 + MAX_INGREDIENTS + len(str(layout.cook_time))
    players = {int(s.pos[index, p]): p for p in range(NUM_PLAYERS)}
    lines = [f"{layout.name}  timestep {int(s.timestep[index])}"]
    for y in range(layout.height):
        row = [_ansi_cell(layout, s, index, layout.cell(x, y), players).ljust(width) for x in range(layout.width)]
        lines.append(" ".join(row).rstrip())
    return "\n".join(lines)
