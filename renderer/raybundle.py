"""Global ray-bundle stochastic iteration (Szirmay-Kalos): the Python-facing engine.

:class:`RayBundleIteration` owns the patches, the fixed eye samples and the iteration
state of one scene. Each call of :meth:`RayBundleIteration.step` runs one iteration of
``docs/raybundle.md`` and returns its eye image; single images do not converge, their
running average (:meth:`RayBundleIteration.iterate`, :attr:`RayBundleIteration.image`)
does. Random numbers are a pure function of ``(seed, iteration)``, so a run is
reproducible and independent of the thread count.

The technique ``raybundle`` of :func:`renderer.render.render` wraps this engine
(:mod:`renderer.techniques.raybundle`); the misseries adapter
(:mod:`renderer.adapters.raybundle`) and the combined renderer drive it directly.
"""

from __future__ import annotations

import math
import time

import numpy as np

from renderer.kernels import materials
from renderer.kernels.data import KernelScene
from renderer.kernels.firstshot import (
    PatchLightSamples,
    cache_lambertian,
    eye_first_shot,
    new_patch_samples,
    patch_first_shot,
)
from renderer.kernels.raybundle import (
    ALL_CHANNELS,
    GATHER_PATCH,
    GATHER_RAY,
    GATHER_RAY_FLAT,
    RADIANCE_CHANNELS,
    BundleData,
    EyeSamples,
    accumulate_frame,
    bundle_gather,
    bundle_gather_terms,
    bundle_reflect,
    bundle_transfer,
    emission_image,
    find_eye_samples,
    new_transfer_scratch,
    patch_normals,
    vertex_density,
    vertex_state,
)
from renderer.kernels import vec
from renderer.kernels.camera import pixels_seeing
from renderer.kernels.rng import uniform_array
from renderer.patches import Patches, subdivide
from renderer.scene.model import CONDUCTOR

DEFAULT_PATCHES = 25_000
DEFAULT_LINES_PER_PATCH = 1.0  # lines crossing a patch of mean area in one iteration, on average
DEFAULT_EYE_SPP = 8  # with the emission seen directly apart, 8 beat 16 at equal time (docs/raybundle.md)
DEFAULT_EYE_PER_ITERATION = {"ray": 1, "ray-flat": 1, "patch": 4}  # eye samples per pixel gathered in one iteration (in rotation)
DEFAULT_EMISSION_SPP = 64  # camera samples per pixel of the emission seen directly
GATHERS = {"ray": GATHER_RAY, "ray-flat": GATHER_RAY_FLAT, "patch": GATHER_PATCH}
DEFAULT_BURN_IN = 16
DEFAULT_CHAINS = 3  # chains taking turns along the orthogonal axes of random frames
DEFAULT_FIRST_SHOT_EYE = 128  # first-shot sample pairs per pixel, shared out over its eye samples
DEFAULT_FIRST_SHOT_PATCH = 16  # fixed first-shot sample pairs per patch
_DIRECTION_STREAM = 2**40  # the "pixel" index of the per-iteration random numbers


def _positive_int(name: str, value) -> int:
    if isinstance(value, bool) or int(value) != value or value < 1:
        raise ValueError(f"{name}: expected a positive integer, got {value!r}")
    return int(value)


def iteration_direction(seed: int, iteration: int, chains: int = 1) -> tuple[np.ndarray, float, float]:
    """Global direction and grid shift of step ``iteration`` when ``chains`` chains take turns.

    Steps ``k chains .. k chains + chains - 1`` take the axes of one uniformly random
    orthonormal frame ``k`` (``chains`` <= 3): each axis alone is uniform on the sphere and
    the frames are independent, so every chain's own directions are independent and uniform,
    while the chains' directions of one frame are orthogonal (*Orthogonal chains* in
    docs/raybundle.md). With one chain, the direction is the frame's first axis.
    """
    frame, axis = divmod(iteration, chains)
    u = uniform_array(np.uint64(seed), np.uint64(_DIRECTION_STREAM), np.uint64(frame), 5)
    z = 1.0 - 2.0 * u[0]
    phi = 2.0 * math.pi * u[1]
    r = math.sqrt(max(0.0, 1.0 - z * z))
    d = (r * math.cos(phi), r * math.sin(phi), z)
    if axis > 0:
        # a uniform angle on the great circle orthogonal to d: the second axis; the third is their cross product
        e1 = vec.normalize(vec.cross(d, (1.0, 0.0, 0.0) if abs(d[0]) < 0.9 else (0.0, 1.0, 0.0)))
        e2 = vec.cross(d, e1)
        c, s = math.cos(2.0 * math.pi * u[4]), math.sin(2.0 * math.pi * u[4])
        second = tuple(c * a + s * b for a, b in zip(e1, e2))
        d = second if axis == 1 else vec.cross(d, second)
    d = np.array(d)
    shift = uniform_array(np.uint64(seed), np.uint64(_DIRECTION_STREAM), np.uint64(iteration), 4)
    return d, float(shift[2]), float(shift[3])


def default_lines(patches: Patches, radius: float, lines_per_patch: float = DEFAULT_LINES_PER_PATCH) -> int:
    """Lines per axis for which a patch of mean area is crossed ``lines_per_patch`` times per iteration.

    Over a uniform direction a patch of area ``A`` meets ``A E|cos| / delta^2 = A / (2 delta^2)``
    lines of spacing ``delta = 2 R / lines``; with ``A`` the mean patch area this gives
    ``lines = sqrt(8 R^2 lines_per_patch / A)``. An iteration's noise is mostly that of its one
    global direction, while the transfer's cost grows like ``lines^2``: at 25,000 patches the
    noise of 0.7 lines per patch was 1.10 (cornell-box) and 1.87 (room) times that of 11
    lines per patch (512^2), of 2 lines per patch 1.09 times (room; docs/raybundle.md), with
    the flat ray gather. With the Gouraud ray gather, 1 line per patch beat 2 at equal time
    on cornell-box by 4-9% (four paired seeds) and matched them on room.
    """
    mean_area = float(patches.patch_area.sum()) / patches.n_patches
    return max(8, math.ceil(math.sqrt(8.0 * radius * radius * lines_per_patch / mean_area)))


def bundle_data(kernel_scene: KernelScene, patches: Patches) -> BundleData:
    """Kernel tables of ``patches`` on the scene, with the scene's bounding sphere."""
    mesh = kernel_scene.mesh
    normal = np.empty((len(mesh.triangles), 3))
    shading = np.empty((patches.n_patches, 3))
    patch_normals(mesh, patches.patch_triangle, patches.patch_center, normal, shading)
    lo, hi = mesh.positions.min(axis=0), mesh.positions.max(axis=0)
    center = 0.5 * (lo + hi)
    radius = float(0.5 * np.linalg.norm(hi - lo) * (1.0 + 1e-6)) or 1.0
    return BundleData(
        normal,
        patches.tri_n,
        patches.tri_patch_offset,
        patches.tri_vertex_offset,
        patches.lattice_to_vertex,
        patches.patch_triangle,
        patches.patch_area,
        shading,
        patches.vertex_patch_ptr,
        patches.vertex_patch,
        patches.vertex_patch_weight,
        center,
        radius,
    )


def eye_samples(kernel_scene: KernelScene, bundle: BundleData, eye_spp: int, seed: int,
                first_shot_samples: int = 0, through_mirrors: bool = False) -> EyeSamples:
    """The fixed primary hits: ``eye_spp`` jittered samples per pixel.

    With ``first_shot_samples > 0`` each hit also gets its first-shot direct light from that
    many sample pairs (eq. 5.4, 5.6; :func:`refine_first_shot` adds more); else the direct
    fields are zero. With ``through_mirrors`` a hit on a mirror is carried on to the first
    surface seen in it (docs/raybundle.md, *Mirrors seen from the eye*).
    """
    cam = kernel_scene.camera
    n = cam.width * cam.height * eye_spp
    arrays = EyeSamples(
        np.empty(n, dtype=np.int32),
        np.empty(n, dtype=np.int32),
        np.empty(n, dtype=np.int32),
        np.empty((n, 3), dtype=np.int32),
        *(np.zeros((n, 3)) for _ in range(10)),
        np.zeros(n),
    )
    find_eye_samples(kernel_scene, bundle, eye_spp, np.uint64(seed), *arrays[:11], bool(through_mirrors))
    if first_shot_samples > 0:
        refine_first_shot(kernel_scene, arrays, np.arange(n), 0, first_shot_samples, seed)
    return arrays


def refine_first_shot(kernel_scene: KernelScene, eye: EyeSamples, rows: np.ndarray, done: int, total: int,
                      seed: int) -> None:
    """Take the first shot of eye samples ``rows`` from ``done`` to ``total`` sample pairs each (in place)."""
    rows = np.ascontiguousarray(rows, dtype=np.int64)
    if total > done and rows.size:
        eye_first_shot(kernel_scene, eye, rows, int(done), int(total), np.uint64(seed), eye.direct, eye.direct_rw,
                       eye.direct_rb, eye.direct_moment)


def patch_light_samples(kernel_scene: KernelScene, bundle: BundleData, n_samples: int, seed: int,
                        lambertian_only: bool = False) -> PatchLightSamples:
    """The first shot's fixed samples of every patch, ``n_samples`` pairs (none for 0).

    ``lambertian_only``: every patch reflects them by its Lambertian lobes alone (``glossy_first=False``).
    """
    samples = new_patch_samples(len(bundle.patch_area), n_samples)
    if n_samples > 0:
        ks = kernel_scene
        patch_first_shot(ks.mesh, ks.materials, ks.emitters, ks.bvh, ks.lights, ks.camera, ks.max_depth, ks.rr_depth,
                         bundle, np.uint64(seed), *samples[:3])
        cache_lambertian(ks.mesh, ks.materials, bundle, samples, bool(lambertian_only))
    return samples


class BatchMeans:
    """Per-pixel batch means of a stream of correlated images.

    Successive iterations share their state, so their images are correlated and the plain
    sample variance understates the error of the average. Means of batches of ``batch``
    consecutive images are nearly independent once a batch is long against the chain's
    memory (a few bounces), and their spread gives the variance of the overall mean.
    """

    def __init__(self, shape: tuple[int, ...], batch: int = 16):
        self.batch = _positive_int("batch", batch)
        self.current = np.zeros(shape)
        self.in_current = 0
        self.sum = np.zeros(shape)
        self.sum_sq = np.zeros(shape)
        self.n_batches = 0

    def add(self, image: np.ndarray) -> None:
        """Add one image; a batch closes every ``batch`` images."""
        self.current += image
        self.added()

    def added(self) -> None:
        """Count one image its caller has already added into :attr:`current` (a batch may close)."""
        self.in_current += 1
        if self.in_current == self.batch:
            mean = self.current / self.batch
            self.sum += mean
            self.sum_sq += mean * mean
            self.n_batches += 1
            self.current[...] = 0.0
            self.in_current = 0

    def variance_of_mean(self) -> np.ndarray:
        """Variance of the mean of all closed batches (zeros below two batches)."""
        n = self.n_batches
        if n < 2:
            return np.zeros_like(self.sum)
        mean = self.sum / n
        return np.maximum(self.sum_sq / n - mean * mean, 0.0) / (n - 1)


class RayBundleIteration:
    """Ray-bundle stochastic iteration on one scene.

    Parameters
    ----------
    kernel_scene
        The scene as :func:`renderer.kernels.data.prepare_scene` gives it. A bounded
        ``max_depth`` keeps one state layer per reflection (:attr:`layers`,
        docs/raybundle.md, *A bounded path length*); ``incoming_terms`` need ``max_depth`` -1.
    patches
        Target patch count, at least one per triangle, or a ready
        :class:`renderer.patches.Patches`; by default 25,000 or the triangle count, whichever
        is larger (a mesh finer than 25,000 patches keeps its triangles as patches).
    max_edge
        Subdivide by longest patch edge instead of by count (scene units).
    lines
        Lines per axis of the bundle grid over the bounding disk (``lines^2`` per iteration
        up to the disk's share pi/4). Default :func:`default_lines`: about one line per
        patch and iteration (the noise of an iteration is mostly that of its one direction,
        and the Gouraud ray gather averages the line noise of neighbouring patches; more
        lines cost time and barely lower it).
    eye_spp
        Fixed primary hits per pixel (stratified, box filter).
    eye_per_iteration
        Primary hits per pixel gathered in one iteration (a divisor of ``eye_spp``; default
        1 for the ray gather, ``gcd(eye_spp, 4)`` for the patch gather): iteration n gathers
        block ``n mod m`` of the pixel's hits, ``m = eye_spp / eye_per_iteration``, so every
        fixed hit enters the running average equally often. An iteration's noise is shared
        by the hits of a pixel (they see the same patches along the same direction), so
        gathering all of them each time buys little but costs ``eye_spp`` gathers; the
        rotation keeps the anti-aliasing of all of them.
    gather
        How a primary hit gets this iteration's incoming radiance: ``"ray"`` (default) casts
        the ray from the hit along the global direction and reads the state where it meets a
        patch (a final gather: exact at the hit, so the patch discretization enters one
        bounce later and is smoothed by the integral over the hemisphere), Gouraud-
        interpolated over the patches around that point, which averages their line noise;
        ``"ray-flat"`` reads the state of the one patch the ray meets; ``"patch"``
        interpolates the patches' received flux at the hit (Gouraud), which costs no ray
        but shows the discretization directly (docs/raybundle.md, *Gathering at the eye*).
    emission_spp
        Camera samples per pixel of the emission seen directly, estimated apart from the
        eye samples at set-up (a lamp seen edge-on needs many; each costs one ray); 0 takes
        it from the eye samples.
    chains
        Independent chains (1 to 3) that take turns, step by step: the steps of one turn go
        along the orthogonal axes of one random frame, so each chain's directions are
        independent and uniform (each chain is unbiased) while one turn's gathers at a point
        see orthogonal directions, which stratifies the turn's estimate of the incoming
        light (docs/raybundle.md, *Orthogonal chains*). Each step is one iteration of one chain.
    burn_in
        Iterations of each chain run before the running average starts, so that the first
        images, which lack the longer paths, do not bias it.
    incoming_terms
        Carry the incoming terms ``I_1, I_2`` of THEORY.md section 5 with the radiance.
    first_shot
        Compute the direct light once by light sampling (docs/raybundle.md, *First shot*)
        and iterate only the light reflected after it; ``False`` gives the plain iteration,
        whose source is the emission.
    glossy_first
        Iterate the light whose first reflection is by a glossy lobe (with the first shot: the
        source's part reflected by the patches' non-Lambertian lobes). ``False`` keeps only the
        Lambertian lobes' part of every patch's source, which leaves the paths of three or more
        segments first reflected by a glossy lobe out of the image, for the combined renderer,
        whose BDPT takes them (docs/combined.md, *Light reflected first by a glossy surface*).
    through_mirrors
        Carry the eye's rays on through the mirrors they meet (``conductor`` surfaces), so that
        the image shows what the mirrors reflect (docs/raybundle.md, *Mirrors seen from the
        eye*). ``None`` (default): wherever the scene's path length is unbounded and the
        incoming terms are not carried (the seed weighting's terms and the path-length layers
        count no mirror bounce).
    first_shot_eye, first_shot_patch
        Sample pairs of the first shot (a light sample and a cosine-weighted direction) per
        pixel (shared out over its eye samples, at least one each) and per patch.
    seed
        Seeds the directions, grid shifts and eye jitter.
    """

    def __init__(self, kernel_scene: KernelScene, patches: int | Patches | None = None,
                 max_edge: float | None = None, lines: int | None = None, eye_spp: int = DEFAULT_EYE_SPP,
                 eye_per_iteration: int | None = None, gather: str = "ray", emission_spp: int = DEFAULT_EMISSION_SPP,
                 chains: int = DEFAULT_CHAINS, burn_in: int = DEFAULT_BURN_IN, incoming_terms: bool = False,
                 first_shot: bool = True, glossy_first: bool = True, through_mirrors: bool | None = None,
                 first_shot_eye: int = DEFAULT_FIRST_SHOT_EYE, first_shot_patch: int = DEFAULT_FIRST_SHOT_PATCH,
                 seed: int = 0):
        start = time.perf_counter()
        if kernel_scene.max_depth >= 0 and incoming_terms:
            raise ValueError(f"incoming_terms (the seed weighting's ray-bundle terms): expected a scene with "
                             f"max_depth -1, the scene's <integrator> has max_depth {kernel_scene.max_depth}")
        self.kernel_scene = kernel_scene
        self.eye_spp = _positive_int("eye_spp", eye_spp)
        if gather not in GATHERS:
            raise ValueError(f"gather: expected one of {', '.join(GATHERS)}, got {gather!r}")
        self.gather = gather
        if eye_per_iteration is None:
            eye_per_iteration = math.gcd(self.eye_spp, DEFAULT_EYE_PER_ITERATION[gather])
        self.eye_per_iteration = _positive_int("eye_per_iteration", eye_per_iteration)
        if self.eye_spp % self.eye_per_iteration:
            raise ValueError(f"eye_per_iteration: expected a divisor of eye_spp = {self.eye_spp}, "
                             f"got {eye_per_iteration!r}")
        if isinstance(emission_spp, bool) or int(emission_spp) != emission_spp or emission_spp < 0:
            raise ValueError(f"emission_spp: expected a non-negative integer, got {emission_spp!r}")
        self.emission_spp = int(emission_spp)
        self.chains = _positive_int("chains", chains)
        if self.chains > 3:
            raise ValueError(f"chains: expected 1, 2 or 3 (the axes of one frame), got {chains!r}")
        if isinstance(burn_in, bool) or int(burn_in) != burn_in or burn_in < 0:
            raise ValueError(f"burn_in: expected a non-negative integer, got {burn_in!r}")
        self.burn_in = int(burn_in)
        if int(seed) != seed or not 0 <= seed < 2**63:
            raise ValueError(f"seed: expected a non-negative integer, got {seed!r}")
        self.seed = int(seed)
        if isinstance(patches, Patches):
            if max_edge is not None:
                raise ValueError("max_edge: give it only when patches is a count")
            self.patches = patches
        elif max_edge is not None:
            self.patches = subdivide(kernel_scene.mesh, max_edge=max_edge)
        else:
            n_triangles = len(kernel_scene.mesh.triangles)
            if patches is None:
                patches = max(DEFAULT_PATCHES, n_triangles)
            elif _positive_int("patches", patches) < n_triangles:
                raise ValueError(f"patches: expected at least one patch per triangle ({n_triangles} triangles), "
                                 f"got {patches!r}")
            self.patches = subdivide(kernel_scene.mesh, target_patches=int(patches))
        if first_shot not in (True, False):  # 1 / 0 accepted, as the command line's --option gives them
            raise ValueError(f"first_shot: expected True or False, got {first_shot!r}")
        self.first_shot = bool(first_shot)
        first_shot_eye = _positive_int("first_shot_eye", first_shot_eye) if self.first_shot else 0
        first_shot_eye = -(-first_shot_eye // self.eye_spp)  # per eye sample, rounded up
        first_shot_patch = _positive_int("first_shot_patch", first_shot_patch) if self.first_shot else 0
        # A bounded path length keeps one state layer per reflection since the source (None: one
        # state for every length); a path gathered from layer j has j + 2 segments, the first
        # shot's source being layer 1 and the emission layer 0.
        max_depth = kernel_scene.max_depth
        self.layers = None if max_depth < 0 else max(0, max_depth - 1 - int(self.first_shot))
        self.burn_in = max(self.burn_in, self.layers or 0)  # every layer filled before the average
        if through_mirrors is None:
            through_mirrors = max_depth < 0 and not incoming_terms
        elif through_mirrors not in (True, False):
            raise ValueError(f"through_mirrors: expected True, False or None, got {through_mirrors!r}")
        elif through_mirrors and (max_depth >= 0 or incoming_terms):
            raise ValueError("through_mirrors: needs a scene with max_depth -1 and no incoming terms (neither the "
                             "path-length layers nor the seed weighting's terms count a mirror bounce)")
        self.through_mirrors = bool(through_mirrors)
        self.bundle = bundle_data(kernel_scene, self.patches)
        self.lines = default_lines(self.patches, self.bundle.radius) if lines is None else _positive_int("lines", lines)
        self.eye = eye_samples(kernel_scene, self.bundle, self.eye_spp, self.seed,
                               through_mirrors=self.through_mirrors)
        cam = kernel_scene.camera
        self.first_shot_pairs = np.zeros(cam.height * cam.width, dtype=np.int64)  # per eye sample, by pixel
        self.first_shot_seconds = 0.0  # spent on the first shot at the eye
        self._direct_at_eye = self.first_shot and not 0 <= max_depth < 2  # else no direct light there
        self.refine_first_shot(np.ones((cam.height, cam.width), dtype=bool), first_shot_eye * self.eye_spp)
        if glossy_first not in (True, False):
            raise ValueError(f"glossy_first: expected True or False, got {glossy_first!r}")
        if not glossy_first and not self.first_shot:
            raise ValueError("glossy_first=False: needs the first shot (the source it leaves out)")
        self.source = patch_light_samples(kernel_scene, self.bundle, first_shot_patch, self.seed,
                                          lambertian_only=not glossy_first)
        self.n_channels = ALL_CHANNELS if incoming_terms else RADIANCE_CHANNELS * max(1, self.layers or 1)
        n_patches, n_vertices = self.patches.n_patches, self.patches.n_vertices
        self.states = [np.zeros((n_patches, 2, self.n_channels)) for _ in range(self.chains)]
        self.flux = np.zeros_like(self.states[0])
        self.scratch = new_transfer_scratch(n_patches, self.n_channels)
        # the Gouraud vertex values the gather reads (of the layers' sum, with layers)
        self.density = np.zeros((n_vertices, 2, ALL_CHANNELS if incoming_terms else RADIANCE_CHANNELS))
        cam = kernel_scene.camera
        self.width, self.height = cam.width, cam.height
        self.emission = np.zeros((self.width * self.height, 3))  # the emission seen directly, if apart
        self.emission_variance = np.zeros_like(self.emission)
        if max_depth == 0:  # not even the emitters seen directly
            self.eye.emission[:] = 0.0
        elif self.emission_spp > 0:
            seen = kernel_scene.mesh.emitter >= 0  # the triangles through which an emitter may be seen
            if self.through_mirrors:
                seen |= kernel_scene.materials[kernel_scene.mesh.material, materials.KIND] == CONDUCTOR
            corners = kernel_scene.mesh.positions[kernel_scene.mesh.triangles[seen]]
            emission_image(kernel_scene, self.emission_spp, np.uint64(self.seed), pixels_seeing(cam, corners),
                           self.emission, self.emission_variance, self.through_mirrors)
        self._frame = np.zeros((self.width * self.height, 3))
        self.total = np.zeros((self.height, self.width, 3))
        self.direct_total = np.zeros_like(self.total)  # the first shot's part of ``total`` (:attr:`direct_part`)
        self._direct_blocks = None  # per gather block, the eye first shot's image (:meth:`direct_image`)
        self.batches = BatchMeans(self.total.shape)
        self.iterations = 0  # iterations in the running average
        self.steps = 0  # iterations run, burn-in included
        self.lines_cast = 0
        self._index_offset = 0  # added to ``steps`` to index the directions and shifts (:meth:`branch`)
        self._burn_in_steps = self.burn_in * self.chains
        self.escaped_power = 0.0  # RGB power that left through the lines' ends, summed (layer 0 only, with layers)
        self.directions = [iteration_direction(self.seed, c, self.chains)[0] for c in range(self.chains)]
        self._transferred = self.directions[0]  # the direction the flux last arrived along
        _, self.shift_x, self.shift_y = iteration_direction(self.seed, 0, self.chains)
        if self.layers != 0:
            for state, d in zip(self.states, self.directions):
                bundle_reflect(kernel_scene, self.bundle, self.source, self.flux, d, d, state, self.layers or 0)
        self.setup_seconds = time.perf_counter() - start

    @property
    def _chain(self) -> int:
        """The chain whose turn the next step is."""
        return (self.steps + self._index_offset) % self.chains

    @property
    def state(self) -> np.ndarray:
        """The state the next step transfers: that of the chain whose turn it is."""
        return self.states[self._chain]

    @property
    def direction(self) -> np.ndarray:
        """The global direction of the next step (its chain's current direction)."""
        return self.directions[self._chain]

    @property
    def image(self) -> np.ndarray:
        """The running average of the eye images [H, W, 3] (zeros before any iteration)."""
        return self.total / max(self.iterations, 1)

    def refine_first_shot(self, pixels: np.ndarray, pairs: int) -> None:
        """Take the first shot at the eye of ``pixels`` ([H, W] mask) to ``pairs`` sample pairs per pixel.

        The pairs are shared out over the pixel's eye samples (rounded up); a pixel that has
        as many already keeps its values. The pairs of an eye sample are the same whenever
        they are drawn, so a refined first shot equals one of that many pairs at once (up to
        rounding), and refining pixels chosen from anything but their own first shot keeps
        the image unbiased. Images of steps run before a refinement hold the earlier values.
        """
        if not self._direct_at_eye:
            return
        per_sample = -(-_positive_int("pairs", pairs) // self.eye_spp)
        pixels = np.asarray(pixels, dtype=bool).ravel()
        if pixels.shape != self.first_shot_pairs.shape:
            raise ValueError(f"refine_first_shot: expected a mask of {self.first_shot_pairs.size} pixels, "
                             f"got {pixels.size}")
        start = time.perf_counter()
        for done in np.unique(self.first_shot_pairs[pixels]):
            chosen = np.flatnonzero(pixels & (self.first_shot_pairs == done))
            if done < per_sample:
                rows = (chosen[:, None] * self.eye_spp + np.arange(self.eye_spp)).ravel()
                refine_first_shot(self.kernel_scene, self.eye, rows, done, per_sample, self.seed)
                self.first_shot_pairs[chosen] = per_sample
        self._direct_blocks = None
        self.first_shot_seconds += time.perf_counter() - start

    @property
    def next_block(self) -> int:
        """The block of eye samples the next gathered step reads (they take turns: ``eye_per_iteration``)."""
        return self.steps % (self.eye_spp // self.eye_per_iteration)

    def direct_image(self, block: int | None = None) -> np.ndarray:
        """The first-shot direct light at the eye per pixel [H, W, 3]: of every eye sample, or of gather ``block``'s.

        It is the part of each eye image that paths of two segments make (eq. 5.4), fixed for
        the run: a step's image holds that of the block it gathers (:attr:`next_block`), so
        ``image - direct_part`` is the light reflected more than once.
        """
        shape = (self.height, self.width, self.eye_spp, 3)
        if block is None:
            return self.eye.direct.reshape(shape).mean(axis=2)
        if self._direct_blocks is None:
            blocks = self.eye_spp // self.eye_per_iteration
            direct = self.eye.direct.reshape(self.height, self.width, blocks, self.eye_per_iteration, 3)
            self._direct_blocks = direct.mean(axis=3).transpose(2, 0, 1, 3).copy()
        return self._direct_blocks[block]

    @property
    def direct_part(self) -> np.ndarray:
        """The first-shot direct light inside :attr:`image` [H, W, 3] (the blocks its iterations gathered)."""
        return self.direct_total / max(self.iterations, 1)

    def variance(self) -> np.ndarray:
        """Variance of each pixel of :attr:`image` from batch means (see :class:`BatchMeans`)."""
        return self.batches.variance_of_mean()

    def fixed_variance(self, terms: bool = False, emission: bool = True) -> np.ndarray:
        """Variance [H, W] (mean over RGB) of the part of each pixel that no iteration changes.

        Every image holds the same first-shot direct light of the pixel's fixed eye samples
        and the same emission seen directly (:attr:`emission`, or the eye samples' own for
        :meth:`step_terms`, ``terms=True``, and when ``emission_spp`` is 0): drawn once, so
        the batch means cannot see their error. Their spread over their count gives it.
        ``emission=False`` leaves out the variance of the separate emission image
        (:attr:`emission_variance`), for a caller that does not weight that image (the
        combined renderer's prefix weights take it whole).
        """
        spp, shape = self.eye_spp, (self.height, self.width)
        eye_emission = terms or self.emission_spp == 0
        fixed = self.eye.direct + self.eye.emission if eye_emission else self.eye.direct
        own = np.zeros(shape)
        if spp > 1:
            own = fixed.mean(axis=1).reshape(*shape, spp).var(axis=2, ddof=1) / spp
        if emission and not eye_emission:
            own = own + self.emission_variance.mean(axis=1).reshape(shape)
        return own

    def first_shot_light_variance(self) -> np.ndarray:
        """The light-sample part of :meth:`fixed_variance`'s first shot [H, W], as independent samples would have it.

        Per eye sample, the spread of its sample pairs' values over their number (from
        ``eye.direct_moment``); per pixel their mean over ``eye_spp``. The rest of the first
        shot's variance is the spread of the eye samples' positions, which more pairs do not
        lower. The pairs are well spread, so their real error is smaller: an upper bound.
        """
        shape = (self.height, self.width)
        samples = np.repeat(np.maximum(self.first_shot_pairs, 1), self.eye_spp)
        mean = self.eye.direct.mean(axis=1)
        spread = np.maximum(self.eye.direct_moment - mean * mean, 0.0) / (2 * samples)
        return spread.reshape(*shape, self.eye_spp).mean(axis=2) / self.eye_spp

    def _gathered(self, values: np.ndarray) -> np.ndarray:
        """The state or flux the gather reads: with layers, their sum (every path within the bound)."""
        if (self.layers or 0) <= 1:  # one state, or one layer: read as it is
            return values
        return values.reshape(values.shape[0], 2, self.layers, RADIANCE_CHANNELS).sum(axis=2)

    def _transfer(self) -> None:
        """Step 1: transfer the state along this iteration's lines (none when the bound leaves no bounce)."""
        if self.layers == 0:
            return
        cast, escaped = bundle_transfer(self.kernel_scene.bvh, self.bundle, self.direction, self.lines,
                                        self.shift_x, self.shift_y, self.state, self.scratch, self.flux)
        self.lines_cast += int(cast)
        self.escaped_power += float(escaped)

    def _vertex_values(self) -> None:
        """Step 2: the Gouraud vertex values the gather reads (none for the flat ray gather)."""
        if self.gather == "patch":
            vertex_density(self.bundle, self._gathered(self.flux), self.density)
        elif self.gather == "ray":
            vertex_state(self.bundle, self._gathered(self.state), self.density)

    def _advance(self) -> None:
        """Step 4: draw the next direction and reflect the received flux towards it."""
        chain = self._chain
        index = self.steps + self._index_offset
        d_next = iteration_direction(self.seed, index + self.chains, self.chains)[0]  # the chain's next step
        if self.layers != 0:
            bundle_reflect(self.kernel_scene, self.bundle, self.source, self.flux, self.directions[chain], d_next,
                           self.states[chain], self.layers or 0)
        self._transferred = self.directions[chain]
        self.directions[chain] = d_next
        self.steps += 1
        _, self.shift_x, self.shift_y = iteration_direction(self.seed, index + 1, self.chains)

    def branch(self, chains: int) -> None:
        """Go on as ``chains`` chains (2 or 3) that all start from this one chain's state.

        Each new chain reflects the flux the last step received towards a direction of its
        own, so from here every chain is the single chain's iteration continued: each is
        unbiased with respect to the same limit, and their turns are stratified (*Orthogonal
        chains* in docs/raybundle.md) without a burn-in of their own. The step index jumps so
        that the next turn takes the remaining axes of the frame the one chain's next direction
        came from, and later turns frames no step used before. The combined renderer burns in
        one chain and branches it before its pilot's iterations.
        """
        if self.chains != 1:
            raise ValueError(f"branch: expected a single chain to branch, this iteration has {self.chains}")
        chains = _positive_int("chains", chains)
        if not 2 <= chains <= 3:
            raise ValueError(f"branch: expected 2 or 3 chains (the axes of one frame), got {chains!r}")
        self.run_burn_in()
        # step T of one chain used frame T; as chains' step T + (chains - 1) T it is frame T's first axis
        self._index_offset = (chains - 1) * self.steps
        self.chains = chains
        index = self.steps + self._index_offset
        for c in range(1, chains):
            d = iteration_direction(self.seed, index + c, chains)[0]
            state = self.states[0].copy()
            if self.layers != 0:
                bundle_reflect(self.kernel_scene, self.bundle, self.source, self.flux, self._transferred, d, state,
                               self.layers or 0)
            self.states.append(state)
            self.directions.append(d)

    def _gathered_step(self) -> None:
        """One iteration; its eye image, without the emission seen directly, is left in ``_frame``."""
        self._transfer()
        self._vertex_values()
        blocks = self.eye_spp // self.eye_per_iteration
        first = (self.steps % blocks) * self.eye_per_iteration
        bundle_gather(self.kernel_scene, self.bundle, self.eye, self.eye_spp, first, self.eye_per_iteration,
                      self._gathered(self.state),
                      self.density, self.direction, GATHERS[self.gather], self.emission_spp == 0, self._frame)
        self._advance()

    def step(self) -> np.ndarray:
        """Run one iteration and return its eye image [H, W, 3] (not added to the average).

        The image is gathered at this iteration's ``eye_per_iteration`` hits per pixel.
        """
        self._gathered_step()
        return (self._frame + self.emission).reshape(self.height, self.width, 3)

    def step_terms(self) -> tuple[np.ndarray, ...]:
        """Run one iteration; per eye sample ``(radiance, w_eye, I_1, I_2)``, each [S, 3].

        Needs ``incoming_terms=True``. Sample ``k`` of pixel ``i`` is row ``i * eye_spp + k``;
        all ``eye_spp`` samples are gathered (the callers weight each sample), and each
        sample's radiance holds the emission that sample sees (not :attr:`emission`).
        """
        if self.n_channels != ALL_CHANNELS:
            raise ValueError("step_terms: build the iteration with incoming_terms=True")
        self._transfer()
        self._vertex_values()
        n = len(self.eye.patch)
        out = tuple(np.empty((n, 3)) for _ in range(4))
        bundle_gather_terms(self.kernel_scene, self.bundle, self.eye, self.state, self.density, self.direction,
                            GATHERS[self.gather], *out)
        self._advance()
        return out

    def run_burn_in(self) -> None:
        """Run the burn-in iterations (``burn_in`` per chain) if they have not run yet."""
        self.advance(max(0, self._burn_in_steps - self.steps))

    def advance(self, n: int) -> None:
        """Run ``n`` iterations whose images nobody keeps: the chain goes on as :meth:`step` takes
        it, without the eye gather (the gather reads the state and changes nothing of it)."""
        if isinstance(n, bool) or int(n) != n or n < 0:
            raise ValueError(f"advance: expected a non-negative number of iterations, got {n!r}")
        for _ in range(int(n)):
            self._transfer()
            self._advance()

    def restart_average(self) -> None:
        """Forget the running average (and its batch means); the chain's state goes on.

        For a caller whose first iterations measured the chain (a pilot) and must not enter
        the image that later iterations make.
        """
        self.total[...] = 0.0
        self.direct_total[...] = 0.0
        self.iterations = 0
        self.batches = BatchMeans(self.total.shape, batch=self.batches.batch)

    def iterate(self, n: int = 1, film=None) -> int:
        """Run ``n`` iterations into the running average (burn-in first); returns non-finite pixels.

        With a :class:`renderer.film.Film`, each eye image is also added to it as one
        sample per pixel. A non-finite pixel value is counted and added as zero.
        """
        self.run_burn_in()
        bad = 0
        total, current = self.total.reshape(-1, 3), self.batches.current.reshape(-1, 3)
        for _ in range(int(n)):
            self.direct_total += self.direct_image(self.next_block)
            self._gathered_step()
            # the frame with the emission, non-finite pixels zeroed, added to the average and the batch
            bad += int(accumulate_frame(self._frame, self.emission, total, current))
            self.batches.added()
            self.iterations += 1
            if film is not None:
                frame = self._frame.reshape(self.height, self.width, 3)
                film.total += frame
                film.total_sq += frame * frame
                film.count += 1
        return bad
