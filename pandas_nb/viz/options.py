"""The options of the viewers, the widgets and the static pictures, in small groups.

Every function and widget of :mod:`pandas_nb.viz` takes its display options as keywords, the way
meshplot does, ``plot(V, F, c, cmap="tab20", wireframe=True)`` or
``render_row(meshes, elev=90, azim=0, size=(3, 3))``, or as whole groups,
``plot(V, F, c, shading=Shading(wireframe=True))`` (a keyword given beside its group overrides that
field). :func:`split_options` sorts them into these objects; each default lives here once.

=========== ======================= ================================================================
keyword     group                   fields
=========== ======================= ================================================================
``coloring`` :class:`Coloring`      ``cmap``, ``vmin``, ``vmax``, ``on``: how ``c`` becomes colours
``shading``  :class:`Shading`       ``flat``, ``wireframe``, ``wire_color``, ``background``, ``light``,
                                    ``ambient``, ``diffuse``, ``point_size``, ``depth_shading``
``view``     :class:`CameraOptions` ``elev``, ``azim``, ``fov``, ``camera``: where the camera looks from
``panel``    :class:`Panel`         ``width``, ``height``, ``controls``, ``static_fallback``, ``title``:
                                    one widget view
``picture``  :class:`Picture`       ``size``, ``dpi``: one PNG
=========== ======================= ================================================================

>>> split_options({"cmap": "tab20", "elev": 90.0}, {"coloring": Coloring, "view": CameraOptions}, "render")
{'coloring': Coloring(cmap='tab20', vmin=None, vmax=None, on=None), 'view': CameraOptions(elev=90.0, azim=30.0, fov=30.0, camera=None)}
"""
from __future__ import annotations

from dataclasses import dataclass, fields, replace

__all__ = ["Coloring", "Shading", "CameraOptions", "Panel", "Picture", "VIEWER_OPTIONS", "PICTURE_OPTIONS",
           "split_options", "pop_group"]


@dataclass(frozen=True)
class Coloring:
    """How a colour argument ``c`` becomes RGB (:func:`pandas_nb.viz.colors.resolve_colors`).

    Attributes:
        cmap: colormap name (or a matplotlib Colormap) for scalars.
        vmin, vmax: the scalar range mapped to the colormap's ends (default the data's).
        on: ``None`` (decide by shape), ``"vertices"`` or ``"faces"``.
    """

    cmap: object = "viridis"
    vmin: float | None = None
    vmax: float | None = None
    on: str | None = None


@dataclass(frozen=True)
class Shading:
    """How a surface is lit and drawn.

    Attributes:
        flat: flat shading (one normal per face) in the widgets; the PNGs are always flat.
        wireframe: draw the edges on top; wire_color: their colour.
        background: colour behind the mesh (widget scene and PNG figure).
        light: (3,) light direction of the PNGs in view coordinates (x right, y up, z towards the
            viewer); ambient, diffuse: the two-sided Lambert term ``ambient + diffuse * |n . l|``.
        point_size: marker area in points^2 of a point cloud (PNG); depth_shading: how much its
            farthest point is darkened, in [0, 1).
    """

    flat: bool = True
    wireframe: bool = False
    wire_color: str = "#222222"
    background: str = "#ffffff"
    light: tuple = (-0.4, 0.6, 0.7)
    ambient: float = 0.35
    diffuse: float = 0.65
    point_size: float = 4.0
    depth_shading: float = 0.45


@dataclass(frozen=True)
class CameraOptions:
    """Where the camera looks from (:mod:`pandas_nb.viz.camera`).

    Attributes:
        elev, azim: view direction in degrees (the widgets and the PNGs alike).
        fov: vertical field of view of the widgets' perspective camera, in degrees.
        camera: a pythreejs camera to share (:func:`pandas_nb.viz.viewer.make_camera`), or None to
            fit one to the mesh.
    """

    elev: float = 15.0
    azim: float = 30.0
    fov: float = 30.0
    camera: object = None


@dataclass(frozen=True)
class Panel:
    """One interactive view.

    Attributes:
        width, height: its size in pixels.
        controls: show the wireframe checkbox under it.
        static_fallback: put a PNG of it into the notebook's saved output (for readers without a
            kernel); title: that picture's title.
    """

    width: int = 360
    height: int = 360
    controls: bool = True
    static_fallback: bool = True
    title: str | None = None


@dataclass(frozen=True)
class Picture:
    """One PNG: ``size`` (width, height) in inches (per panel in a row) and ``dpi``."""

    size: tuple = (4.0, 4.0)
    dpi: int = 100


#: the groups an interactive view takes
VIEWER_OPTIONS = {"coloring": Coloring, "shading": Shading, "view": CameraOptions, "panel": Panel}
#: the groups a static picture takes
PICTURE_OPTIONS = {"coloring": Coloring, "shading": Shading, "view": CameraOptions, "picture": Picture}


def split_options(options: dict, groups: dict, where: str, **defaults) -> dict:
    """Sort keyword options into their groups.

    Args:
        options: the keywords a caller gave: fields of the groups (``cmap="tab20"``) or whole
            groups by their keyword (``shading=Shading(...)``); a field given beside its group
            overrides the group's value.
        groups: keyword -> option class, e.g. :data:`VIEWER_OPTIONS`.
        where: the function's name, for the error message.
        **defaults: field values that replace the classes' defaults for this caller (e.g.
            ``width=300``); a whole group given in ``options`` replaces them too.

    Returns:
        dict keyword -> option object, one per group.

    Raises:
        TypeError: a keyword that is no field of these groups, or a group of the wrong class.
    """
    owner = {f.name: key for key, cls in groups.items() for f in fields(cls)}
    unknown = sorted(set(options) - set(owner) - set(groups))
    unknown_defaults = sorted(set(defaults) - set(owner))
    if unknown or unknown_defaults:
        raise TypeError(f"{where}() got unknown option(s) {unknown or unknown_defaults}; it takes "
                        f"{sorted(owner)} or the groups {sorted(groups)} ({__name__})")
    out = {}
    for key, cls in groups.items():
        given = options.get(key)
        if given is None:
            given = cls(**{k: v for k, v in defaults.items() if owner[k] == key})
        elif not isinstance(given, cls):
            raise TypeError(f"{where}(): {key} must be a {cls.__name__}, got {type(given).__name__}")
        changes = {k: v for k, v in options.items() if owner.get(k) == key}
        out[key] = replace(given, **changes) if changes else given
    return out


def pop_group(options: dict, key: str, cls, where: str):
    """Take one group out of keyword options: the fields of ``cls`` and ``key=cls(...)``.

    For a widget with options of its own (e.g. :class:`~pandas_nb.viz.player.Playback`) besides
    those it hands to its views.

    Returns:
        ``(group object, the other options)``.
    """
    own = {f.name for f in fields(cls)} | {key}
    group = split_options({k: v for k, v in options.items() if k in own}, {key: cls}, where)[key]
    return group, {k: v for k, v in options.items() if k not in own}
