"""The pipeline's settings in one place: the UI, batch mode and the tests all read these.

Defaults are the paper's parameters where it gives one. A settings.json for batch mode
holds any subset, by section: {"import": {"story": 1, "create_cameras": false}}.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path

from .errors import ScanFormatError


#: Units a numeric setting is in: metres, degrees, a share of 0..1, pixels ("" a count or a
#: plain number).
UNITS = ("m", "deg", "share", "px", "")


def setting(default, help_text: str, choices: tuple[str, ...] | dict[str, tuple[str, str]] = (),
            limits: tuple[float, float] | None = None, unit: str = "", label: str = ""):
    """A settings field with the one-line help that the UI shows as its tooltip; for text
    fields the values it may take (a menu in the UI: ids, or ids with a label and a
    description each); for numbers the range batch mode accepts and the N-panel allows
    (inclusive), and its unit; and the N-panel's label where the field's name reads poorly."""
    return field(default=default, metadata={"help": help_text, "choices": choices,
                                            "limits": limits, "unit": unit, "label": label})


#: The texturing methods of the paper's tables (ids kept), each with its N-panel label and
#: what it does; `ours-*` texture from the photos taken along the capture plan.
TEXTURING_METHOD_CHOICES = {
    "colormapopt": ("Color Map Optimization", "Zhou and Koltun's color map optimization "
                                              "(Open3D) on the sharpest scan frames"),
    "planeopt": ("Plane Optimization", "Texel colors on the layout planes and the frames' "
                                       "poses optimized in turn, from the sharpest scan frames"),
    "mvstex": ("MVS-Texturing", "One scan frame per face (MVS-Texturing's view selection), "
                                "from the sharpest scan frames"),
    "seamlesstex": ("Seamless Texturing", "MVS-Texturing plus a shift and color correction "
                                          "per chart, from the sharpest scan frames"),
    "ours-mvstex": ("Recaptured, MVS-Texturing", "The paper's method: MVS-Texturing from the "
                                                 "photos taken along the capture plan"),
    "ours-seamlesstex": ("Recaptured, Seamless", "Seamless Texturing from the photos taken "
                                                 "along the capture plan"),
}
TEXTURING_METHODS = tuple(TEXTURING_METHOD_CHOICES)


@dataclass
class ImportSettings:
    """How a scan is read and shown."""

    story: int = setting(-1, "RoomPlan story to import; -1 takes the lowest", limits=(-1, 100))
    create_cameras: bool = setting(False, "Add a camera object per frame")
    import_mesh: bool = setting(True, "Add the scan's own mesh when it has one")
    layout_path: str = setting("", "Take the layout from this file instead (RoomPlan JSON or "
                                   "USDZ, or a RoomRecon layout.json); empty: the scan's own")


@dataclass
class MeshSettings:
    """Capturing (TSDF fusion) and mesh processing: the paper's section 3.3-3.4 parameters."""

    estimate_layout: bool = setting(False, "Estimate the layout from the scanned walls, floor "
                                           "and ceiling even when the scan has one (a scan "
                                           "without a layout always gets an estimated one)")
    fit_layout: bool = setting(True, "Move each layout plane onto the scanned surface near "
                                     "it before filtering (a layout is never exact)",
                               label="Fit Layout to Scan")
    fit_max_offset: float = setting(0.5, "Layout fitting: how far a plane may move (m)",
                                    limits=(0.0, 3.0), unit="m", label="Max Plane Move")
    fit_max_turn_deg: float = setting(10.0, "Layout fitting: how far a wall may turn about "
                                            "the vertical (degrees)",
                                      limits=(0.0, 45.0), unit="deg", label="Max Wall Turn")
    voxel_size: float = setting(0.02, "TSDF voxel size (m)", limits=(0.002, 0.2), unit="m")
    truncation_voxels: float = setting(4.0, "TSDF truncation distance, in voxels",
                                       limits=(1.0, 20.0), label="Truncation in Voxels")
    depth_max: float = setting(4.0, "Depth beyond this is not fused (m)",
                               limits=(0.3, 20.0), unit="m", label="Max Depth")
    min_views: int = setting(4, "TSDF fusion keeps a surface where at least this many depth "
                                "maps saw it (fewer keeps furniture a sparse scan saw "
                                "briefly, and more noise)", limits=(1, 50), label="Min Views")
    simplify_ratio: float = setting(0.5, "QEM simplification keeps this share of the faces",
                                    limits=(0.01, 1.0), unit="share", label="Faces Kept")
    filter_distance: float = setting(0.05, "Faces this close to a layout plane are removed (m)",
                                     limits=(0.0, 1.0), unit="m", label="Remove Within")
    normal_band: float = setting(0.10, "Faces up to this far from a plane are removed when "
                                       "their normal is aligned with it (m)",
                                 limits=(0.0, 1.0), unit="m", label="Remove Aligned Within")
    normal_angle_deg: float = setting(10.0, "Aligned: the face normal within this angle of "
                                            "the plane's (degrees)", limits=(0.0, 90.0),
                                      unit="deg", label="Alignment Angle")
    loop_filter: bool = setting(True, "Remove faces outside the wall loop (or hull) and "
                                      "outside the floor-to-ceiling range",
                                label="Remove Outside the Room")
    wall_points_per_metre: float = setting(5.0, "Remeshing grid density on walls (per meter)",
                                           limits=(0.5, 100.0), label="Wall Points per Meter")
    floor_grid: int = setting(15, "Floor and ceiling grid points per side of the bounding box",
                              limits=(2, 200), label="Floor Grid Points")
    separate_objects: bool = setting(False, "Also make one object per semantic group")

    def processing(self):
        """The typed settings of the core mesh-processing functions."""
        from .mesh_processing.fusion import FusionSettings
        from .mesh_processing.filtering import FilterSettings
        from .mesh_processing.layout_fit import LayoutFitSettings
        from .mesh_processing.process import MeshProcessingSettings
        from .mesh_processing.remeshing import RemeshSettings

        return MeshProcessingSettings(
            FusionSettings(self.voxel_size, self.truncation_voxels, self.depth_max,
                           self.simplify_ratio, min_views=self.min_views),
            FilterSettings(self.filter_distance, self.normal_band, self.normal_angle_deg,
                           self.loop_filter),
            RemeshSettings(self.wall_points_per_metre, self.floor_grid),
            LayoutFitSettings(self.fit_max_offset, self.fit_max_turn_deg)
            if self.fit_layout else None, self.estimate_layout)


@dataclass
class AcquisitionSettings:
    """Texture image acquisition: C_sampled, the capture plan and C_recaptured (section 3.5)."""

    sample_window: int = setting(4, "Of each run of this many scan frames, the sharpest is "
                                    "kept for texturing", limits=(1, 100),
                                 label="Sharpest of Every")
    sample_min_translation_m: float = setting(0.3, "...and any other that moved this far (m)",
                                              limits=(0.0, 10.0), unit="m",
                                              label="Also Keep When Moved")
    sample_min_rotation_deg: float = setting(20.0, "...or turned this much (degrees)",
                                             limits=(0.0, 180.0), unit="deg",
                                             label="Also Keep When Turned")
    margin: float = setting(0.1, "Extra distance so that a photo covers its sub-plane with room",
                            limits=(0.0, 2.0), unit="m")
    max_distance: float = setting(5.0, "Farthest allowed camera distance to a sub-plane (m)",
                                  limits=(0.3, 50.0), unit="m", label="Max Camera Distance")
    min_subplane_m: float = setting(0.3, "Sub-planes are not split below this size (m)",
                                    limits=(0.05, 20.0), unit="m", label="Smallest Sub-Plane")
    wall_clearance_m: float = setting(0.2, "A camera position keeps this far from the walls (m)",
                                      limits=(0.0, 5.0), unit="m")
    eye_height_m: float = setting(1.5, "Standing camera height above the floor (m)",
                                  limits=(0.2, 5.0), unit="m", label="Camera Height")
    full_floor_ceiling: bool = setting(False, "Cover floor and ceiling fully, not by one "
                                              "sample photo each",
                                       label="Cover Floor and Ceiling Fully")
    max_blocked: float = setting(0.1, "Share of blocked sight lines that makes a position "
                                      "infeasible", limits=(0.0, 1.0), unit="share",
                                 label="Max Blocked Share")
    cover_share: float = setting(0.5, "A photo covers a sub-plane when it sees this share of "
                                      "it (coverage report only: every photo textures)",
                                 limits=(0.01, 1.0), unit="share", label="Coverage Share")
    cover_angle_deg: float = setting(60.0, "...looking within this angle of the planned view "
                                           "(degrees)", limits=(1.0, 90.0), unit="deg",
                                     label="Coverage Angle")

    def plan(self):
        """The core PlanSettings."""
        from .capture_plan.plan import PlanSettings

        return PlanSettings(self.margin, self.max_distance, self.min_subplane_m,
                            self.wall_clearance_m, self.eye_height_m, self.full_floor_ceiling,
                            self.max_blocked)

    def sampling(self):
        """The core SamplingSettings for C_sampled."""
        from .capture_plan.frame_sampling import SamplingSettings

        return SamplingSettings(self.sample_window, self.sample_min_translation_m,
                                self.sample_min_rotation_deg)

    def assignment(self):
        """The core AssignmentSettings for the coverage report and the nearest frames."""
        from .capture_plan.photo_assignment import AssignmentSettings

        return AssignmentSettings(self.cover_share, self.cover_angle_deg)


@dataclass
class TexturingSettings:
    """Texturing (section 3.6): the method, view selection, seam leveling and pose refinement."""

    method: str = setting("ours-mvstex", "Texture from the sharpest scan frames, or "
                                         "(Recaptured) from the photos taken along the "
                                         "capture plan", TEXTURING_METHOD_CHOICES)
    data_term: str = setting("gmi", "How a view's quality for a face is judged", {
        "gmi": ("Gradient Magnitude", "The sharpness the face shows in the view: the "
                                      "integral of the gradient magnitude over it"),
        "area": ("Projected Area", "How large the face shows in the view")},
                             label="View Quality")
    max_angle_deg: float = setting(45.0, "A view textures faces it sees within this angle "
                                         "of their normal (degrees)",
                                   limits=(1.0, 89.0), unit="deg", label="Max View Angle")
    smoothness: float = setting(0.3, "Potts weight on a change of view between neighbors",
                                limits=(0.0, 100.0))
    outlier_removal: bool = setting(False, "Drop views whose color of a face disagrees "
                                           "with the others", label="Remove Outlier Views")
    fill_from_scan: bool = setting(True, "Recaptured methods: faces no photo sees are "
                                         "textured from the sharp scan frames that see them",
                                   label="Fill Gaps From Scan")
    exposure_compensation: bool = setting(True, "Even out the photos' exposure and white "
                                                "balance (a gain per photo and channel, from "
                                                "where they overlap) before choosing views",
                                          label="Even Out Exposure")
    global_leveling: bool = setting(True, "Even out color between patches (per-vertex "
                                          "least squares)", label="Global Seam Leveling")
    local_leveling: bool = setting(True, "Poisson-blend a strip along each patch border",
                                   label="Local Seam Leveling")
    seam_strip_px: int = setting(20, "Width of the Poisson-blended strip along each seam "
                                     "(pixels)", limits=(1, 200), unit="px",
                                 label="Seam Blend Width")
    seam_smoothness: float = setting(0.1, "Global leveling: how smooth the color correction "
                                          "is inside a patch", limits=(0.0, 100.0),
                                     label="Leveling Smoothness")
    pose_refinement: str = setting("auto", "Refine the texture photos' poses against the "
                                           "layout before texturing", {
        "auto": ("Auto", "On for the Recaptured methods, off for the others"),
        "on": ("On", "Always refine the poses"),
        "off": ("Off", "Use the poses as the scan or the photo placement gives them")},
                                   label="Refine Photo Poses")
    chart_search_px: int = setting(3, "Seamless Texturing: how far a chart may shift to line "
                                      "up with its neighbors (pixels)", limits=(0, 50),
                                   unit="px", label="Chart Shift Search")
    colormap_iterations: int = setting(300, "Color Map Optimization: optimizer iterations",
                                       limits=(1, 10000), label="Optimizer Iterations")
    planeopt_texel_m: float = setting(0.005, "Plane Optimization: spacing of the texels on "
                                             "the layout planes (m)", limits=(0.001, 0.1),
                                      unit="m", label="Texel Spacing")
    planeopt_iterations: int = setting(5, "Plane Optimization: rounds of texel colors and "
                                          "camera poses optimized in turn", limits=(1, 100),
                                       label="Optimization Rounds")
    colormap_edge_m: float = setting(0.03, "Color Map Optimization: layout faces are "
                                           "subdivided to about this edge length (m)",
                                     limits=(0.005, 1.0), unit="m",
                                     label="Subdivision Edge Length")

    @property
    def uses_recaptured(self) -> bool:
        """Whether the method textures from C_recaptured rather than C_sampled."""
        return self.method.startswith("ours-")

    @property
    def fills_from_scan(self) -> bool:
        """Whether scan frames (C_sampled) texture what the photos miss."""
        return self.fill_from_scan and self.uses_recaptured

    @property
    def refines_poses(self) -> bool:
        """Whether the texture photos' poses are refined before texturing."""
        return self.pose_refinement == "on" or (self.pose_refinement == "auto"
                                                and self.uses_recaptured)


#: How untextured pixels of a plane image can be filled, each with its label and what it does.
INPAINT_METHOD_CHOICES = {
    "exemplar": ("Exemplar", "Copy the plane's own photographed pixels along the translations "
                             "its material repeats under: tiles, planks and bricks continue "
                             "across the hole"),
    "telea": ("Telea", "OpenCV fast marching (Telea 2004)"),
    "ns": ("Navier-Stokes", "OpenCV Navier-Stokes (Bertalmio 2001)"),
    "onnx": ("ONNX Model", "The LaMa-style model set in the add-on preferences"),
    "none": ("None", "Leave untextured pixels as they are"),
}

#: The glTF files Export can write, each with its label and what it writes.
FILE_FORMAT_CHOICES = {
    "GLB": ("glTF Binary (.glb)", "One file with the images embedded"),
    "GLTF_SEPARATE": ("glTF Separate (.gltf + .bin)", "JSON and binary files that reference "
                                                      "the images in planes/"),
}
#: The file extension of each export format.
FILE_FORMAT_EXTENSIONS = {"GLB": ".glb", "GLTF_SEPARATE": ".gltf"}

#: The engines Plane2Image can use, each with its label and what it does.
PLANE2IMAGE_ENGINES = {
    "WORKBENCH": ("Workbench", "Orthographic Workbench render: flat light, texture color"),
    "CYCLES_BAKE": ("Cycles Bake", "Cycles emission bake, selected to active, onto a quad per "
                                   "plane"),
    "EEVEE": ("EEVEE", "Orthographic EEVEE render (slow without a GPU)"),
    "DIRECT": ("Direct Lookup", "Each pixel read straight from the texture atlas through its "
                                "face's UVs: the same image as a render, without a render "
                                "engine, and fastest"),
}


@dataclass
class Plane2ImageSettings:
    """Plane2Image (section 3.7): how each plane of M_textured becomes one image."""

    engine: str = setting("DIRECT", "Direct lookup from the texture atlases (exact and "
                                    "fastest), orthographic Workbench render, Cycles EMIT "
                                    "bake or EEVEE render", PLANE2IMAGE_ENGINES)
    pixels_per_metre: float = setting(500.0, "Plane image resolution (pixels per meter)",
                                      limits=(10.0, 2000.0), label="Pixels per Meter")


@dataclass
class PostTexturingSettings:
    """Post-texturing (section 3.8): inpainting and SampleMode."""

    inpaint_method: str = setting("exemplar", "How untextured pixels are filled",
                                  INPAINT_METHOD_CHOICES, label="Inpainting Method")
    inpaint_radius: float = setting(3.0, "OpenCV inpainting radius (pixels)",
                                    limits=(1.0, 50.0), unit="px")
    onnx_model_path: str = setting("", "LaMa-style ONNX model for the onnx method",
                                   label="ONNX Model")
    floor_sample: str = setting("", "Image tiled over the floor (SampleMode); empty keeps it")
    ceiling_sample: str = setting("", "Image tiled over the ceiling; empty keeps it")
    sample_width_m: float = setting(0.5, "Sample width (m)", limits=(0.01, 20.0), unit="m")
    sample_height_m: float = setting(0.5, "Sample height (m)", limits=(0.01, 20.0), unit="m")
    sample_offset_m: float = setting(0.0, "Spacing between samples (m)",
                                     limits=(0.0, 5.0), unit="m")
    sample_angle_deg: float = setting(0.0, "Sample angle from the room's main axis "
                                           "(degrees)",
                                      limits=(-360.0, 360.0), unit="deg")


@dataclass
class ExportSettings:
    """Export: the glTF file and its textures."""

    file_format: str = setting("GLB", "One .glb, or a .gltf with separate files",
                               FILE_FORMAT_CHOICES)
    image_format: str = setting("PNG", "Format of the plane images", {
        "PNG": ("PNG", "Lossless"), "JPEG": ("JPEG", "Smaller files, no alpha")},
                                label="Images")
    include_objects: bool = setting(False, "Also export the object mesh (furniture)")


@dataclass
class Settings:
    """Every step's settings."""

    import_: ImportSettings = field(default_factory=ImportSettings)
    mesh: MeshSettings = field(default_factory=MeshSettings)
    capture: AcquisitionSettings = field(default_factory=AcquisitionSettings)
    texturing: TexturingSettings = field(default_factory=TexturingSettings)
    plane2image: Plane2ImageSettings = field(default_factory=Plane2ImageSettings)
    post: PostTexturingSettings = field(default_factory=PostTexturingSettings)
    export: ExportSettings = field(default_factory=ExportSettings)

    SECTIONS = {"import": "import_", "mesh": "mesh", "capture": "capture",
                "texturing": "texturing", "plane2image": "plane2image", "post": "post",
                "export": "export"}

    def to_document(self) -> dict:
        """The settings as a JSON-ready dict keyed by section name."""
        return {name: dataclasses.asdict(getattr(self, attr))
                for name, attr in self.SECTIONS.items()}


def load_settings(path: Path | None) -> Settings:
    """Settings from a settings.json (any subset), the defaults for the rest."""
    settings = Settings()
    if path is None:
        return settings
    from .formats.jsondoc import load_json

    document = load_json(Path(path))
    if not isinstance(document, dict):
        raise ScanFormatError(path, "settings must be a JSON object of sections")
    for name, values in document.items():
        if name not in Settings.SECTIONS:
            raise ScanFormatError(path, f"unknown settings section {name!r}; "
                                        f"known: {sorted(Settings.SECTIONS)}")
        section = getattr(settings, Settings.SECTIONS[name])
        _apply(section, values, path, name)
    return settings


def _apply(section, values, path: Path, name: str) -> None:
    if not isinstance(values, dict):
        raise ScanFormatError(path, f"settings section {name!r} must be an object")
    fields = {f.name: f for f in dataclasses.fields(section)}
    for key, value in values.items():
        if key not in fields:
            raise ScanFormatError(path, f"unknown setting {name}.{key}; known: {sorted(fields)}")
        problem = out_of_range(fields[key], value)  # first: exact for an int of any size
        if problem:
            raise ScanFormatError(path, f"setting {name}.{key} {problem}")
        expected = type(getattr(section, key))
        if expected is float and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        if type(value) is not expected:
            raise ScanFormatError(path, f"setting {name}.{key} must be {expected.__name__}")
        choices = fields[key].metadata.get("choices")
        if choices and value not in choices:
            raise ScanFormatError(path, f"setting {name}.{key} must be one of {list(choices)}")
        setattr(section, key, value)


def out_of_range(settings_field: dataclasses.Field, value) -> str:
    """Why a number is not a valid value of this setting ("" when it is): not finite, or
    outside its limits."""
    limits = settings_field.metadata.get("limits")
    if limits is None or isinstance(value, bool) or not isinstance(value, (int, float)):
        return ""
    unit = {"m": " m", "deg": " degrees", "px": " pixels"}.get(
        settings_field.metadata.get("unit", ""), "")
    low, high = limits
    if (isinstance(value, float) and not math.isfinite(value)) or not low <= value <= high:
        shown = f"{value!r}" if len(repr(value)) <= 20 else f"{value:.3g}" \
            if isinstance(value, float) else f"an integer of {len(str(abs(value)))} digits"
        return f"must be between {low:g} and {high:g}{unit}, got {shown}"
    return ""
