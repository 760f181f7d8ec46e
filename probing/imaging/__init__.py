"""Imaging maths (seed E.3): shared frequency sets, batched probing of every pixel, temporal
pixel alignment and exact frame rendering.  Pure: arrays in, arrays out.

    from fluxprobe.probing.imaging import expand_lattice, probe_pixels, align_pixels
    from fluxprobe.probing.imaging import frame_means, histogram_frames, tone_map
"""

from .align import Alignment, align_pixels
from .discover import DiscoveryPlan, discover_set, pooled_spectrum
from .engine import ENGINES, PixelCoefficients, PixelEngine, origin_rotation, probe_pixels
from .frequencies import FrequencySet, discover_frequencies, expand_lattice
from .refine import refine_fundamental_joint, refine_set
from .render import frame_means, frame_times, histogram_frames, tone_map
from .window import series_offset, window_means

__all__ = [
    "ENGINES",
    "Alignment",
    "FrequencySet",
    "PixelCoefficients",
    "align_pixels",
    "discover_frequencies",
    "DiscoveryPlan",
    "discover_set",
    "expand_lattice",
    "frame_means",
    "frame_times",
    "histogram_frames",
    "origin_rotation",
    "pooled_spectrum",
    "PixelEngine",
    "probe_pixels",
    "refine_fundamental_joint",
    "refine_set",
    "series_offset",
    "tone_map",
    "window_means",
]
