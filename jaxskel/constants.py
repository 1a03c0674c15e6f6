"""Named tolerances and published defaults, each with where its value comes from.

All lengths here are *relative*: they multiply a length measured on the input (its bounding-box
diagonal or a local edge length), so that results do not depend on the input's units.
"""

# --- graph conversion (meshgraph.py) -------------------------------------------------------------
#: Vertices closer than this fraction of the bounding-box diagonal are welded. Coarser than
#: trimesh's absolute 1e-8 so that the result does not depend on units.
WELD_RELATIVE = 1e-7
#: Faces whose area is below this fraction of diag² are degenerate and dropped.
DEGENERATE_AREA_RELATIVE = 1e-14
#: Two components are bridged where their vertices are closer than this multiple of the mean
#: edge length at the two vertices (the seed's "joining of model objects", §3.1).
BRIDGE_GAP_RELATIVE = 0.5
#: Bridge edges carry this constant Laplacian weight: the cotangent weight of an edge shared by two
#: equilateral triangles (2·cot 60°).
BRIDGE_WEIGHT = 2.0 / 3.0**0.5
#: An edge longer than this multiple of the median length of the other edges at both of its
#: ends is a spurious connection (seed §3.1) and its faces are dropped.
SPURIOUS_EDGE_RELATIVE = 12.0

#: Point clouds (cloud.py): the seed's neighbourhood size k = 0.02·n, clamped to this range.
CLOUD_K_MIN = 8
CLOUD_K_MAX = 12
#: Noisy clouds (median surface variation of the k-neighbourhoods above CLOUD_NOISY_VARIATION)
#: use CLOUD_K_NOISY neighbours instead: clean samples of the figures measure below 0.007,
#: noise of 0.5% of the diagonal 0.06-0.10 (cloud.surface_variation).
CLOUD_NOISY_VARIATION = 0.03
CLOUD_K_NOISY = 16
#: Noisy clouds are smoothed by this many steps of projection onto their neighbourhoods' planes
#: before the contraction (cloud.project_to_planes).
CLOUD_SMOOTHING_STEPS = 2
#: A point whose mean distance to its k neighbours exceeds this multiple of the median of its
#: neighbours' own is an outlier (a local outlier factor): kept out of the neighbourhoods and
#: mapped to its nearest inlier. Density changes of 4:1 in area change the factor by about 2.
CLOUD_OUTLIER_FACTOR = 3.0
#: The point path on a mesh samples its faces so that at least this many points cover it.
CLOUD_MIN_POINTS = 1000

#: Grid step of coordinates in a normalised frame (RMS radius 1) before the steps that follow
#: rounding (the kernel's float32 cast, quadric decimation): 2⁻²⁶ ≈ 1.5e-8 (meshgraph.snap).
SNAP = 2.0 ** -26

#: skeletonize contracts a decimated copy of meshes with more vertices than this (decimate.py).
#: Measured on the quadruped and a subdivided camel: see the speed table of docs/benchmarks.md.
SKELETON_MAX_VERTICES = 10_000

# --- cotangent Laplacian (laplacian.py) ----------------------------------------------------------
#: Cotangents are clipped to ±COT_MAX (an angle of about 0.6° or 179.4°). The seed collapses a
#: zero-area face to a point; clipping keeps the same edge strongly tied without inf or NaN.
COT_MAX = 100.0
#: Slot weights are clamped to [W_MIN, W_MAX]: non-negative so that −L is an M-matrix (no
#: fold-overs, and the preconditioner below is exact in structure), and bounded so that a collapsing
#: sliver cannot make the normal equations arbitrarily ill-conditioned.
W_MIN = 0.0
W_MAX = 10.0
#: Squared lengths below this (in normalised units, where the RMS radius is 1) count as zero.
TINY = 1e-30

# --- contraction (contraction.py) ----------------------------------------------------------------
#: Caps on the weights, from the authors' demo code (Au et al. 2008): W_L ≤ 2048·W_L⁰ and W_H ≤ 1e4.
WL_CAP_FACTOR = 2048.0
WH_CAP = 1e4

#: A decimated graph's vertex follows a pose in the frame of three input vertices chosen among
#: this many nearest (MeshGraph.posed).
POSE_FRAME_NEIGHBOURS = 8

# --- skeleton construction (skeleton.py) ---------------------------------------------------------
#: A leaf branch shorter than this multiple of the radius at the junction it hangs from is a bump,
#: not a limb, and is pruned. (1.6 pruned real limbs that contracted short: two of teddy's six
#: limbs, six of the real cow's 23 branches; 0.6 keeps them, and the generated figures keep
#: their limb counts.) The stubs a loop cut leaves (curve.contain) go by CUT_STUB_RELATIVE.
TWIG_RELATIVE = 0.6
CUT_STUB_RELATIVE = 1.6
#: Nodes closer than this fraction of their radius are merged.
MERGE_RELATIVE = 0.25
#: A cloud's triangulation D is trusted as a solid for centring and containment when this fraction
#: of its points pass the inward/outward check of pipeline._solid.
CLOUD_SOLID_AGREEMENT = 0.95
#: The closed surface of a cloud whose D is not trusted (reconstruct.cloud_surface): the band's
#: width r in median edge lengths of D (1 leaves holes on some clean scans, 2 rounds the corners
#: of a noisy hand's fingers more). Fitting is this share of the points within SURFACE_FIT_BANDS
#: · r of its vertices, and of its vertices of the points (noise of 1% of the diagonal spreads
#: the points about 0.5 r to either side). At most this many grid cells along the longest side.
SURFACE_BAND = 1.5
SURFACE_FIT = 0.95
SURFACE_FIT_BANDS = 1.5
#: ... and the points' depths below the closing's surface spread (interquartile range) over at
#: most this many band widths (noise of 1% of the diagonal: 0.15-0.25; 3%: 0.73).
SURFACE_MAX_SPREAD = 0.6
SURFACE_MAX_CELLS = 160
#: Containment (curve.contain): mesh vertices tried per outside point, and rounds of edge
#: splitting. Eight candidates almost always include one whose inward chord is a full
#: cross-section; four rounds let a chord bend around a corner at up to 16 new nodes.
CONTAIN_CANDIDATES = 8
CONTAIN_ROUNDS = 4
#: Sample spacing of the containment check along edges, relative to the bounding-box diagonal
#: (half the spacing of the inside-fraction figure, so what it scores has been checked).
CONTAIN_SPACING = 0.005
#: Routing of edges that still cross the surface (curve.inside_paths): the chord midpoints of the
#: mesh vertices within this multiple of the edge's length of its middle make the path graph, and
#: each point joins this many nearest.
ROUTE_REACH = 4.0
ROUTE_NEIGHBOURS = 16
#: Of those vertices, each edge keeps about this many, one per cell of a grid around its middle
#: (cells of 2·reach·length / √ROUTE_POINTS): a long edge's ball held most of the mesh (the
#: subsampled camel ×4 read from a file: 7,972 of 10k vertices, 0.6 s for two edges).
ROUTE_POINTS = 1024
#: Iterations of the ray-based cross-section centring (curve.centre_in_sections); each moves a
#: node at most half its radius, and two or three reach the centre of a round section.
SECTION_ITERATIONS = 6
#: A node is centred only where no junction lies within this multiple of its section's mean
#: half-width (a limb's nodes inside the body it joins see the body's section; centring them
#: there folds the limb's chain).
SECTION_JUNCTION = 1.5
#: limbs.grow_limbs: a part of the surface farther from the skeleton than it is thick gets a
#: branch when it holds at least LIMB_MIN_AREA of the surface area (a stubby leg of a cow toy:
#: 1-2%; the rounding of a box's corner: below 0.1%) and the branch covers LIMB_COVER of it (a
#: limb's axis covers all of it, a curve through a flat ear a strip) and the section across its
#: outer part is at most LIMB_ASPECT times as wide as thick (the grown legs, ears and arms of
#: spot, cheburashka and the octopus: 1.1-1.4; the rim of a generated palm 2.7-9.2, a bar between
#: two holes of a holed plate 2.1, the fins of libigl's screwdriver handle 2.2-11); at
#: most LIMB_MOST branches, distances to the skeleton sampled LIMB_SPACING of the diagonal apart.
LIMB_MIN_AREA = 0.005
LIMB_COVER = 0.5
LIMB_ASPECT = 2.0
#: ... and a part whose farthest vertex lies less than LIMB_REACH times its median thickness from
#: the skeleton is a body's end, not a limb (a thick holed plate's ends: 1.2-1.3; the stubby legs
#: of spot 1.7, cheburashka's feet 2.0).
LIMB_REACH = 1.5
LIMB_MOST = 32
LIMB_SPACING = 0.0025
#: The tip of a grown limb: the part's vertices within this fraction of its largest distance
#: to the skeleton.
LIMB_TIP_SPREAD = 0.05
#: Rounds of curve.unfold; each takes out at most every third chain node, so a handful clears
#: the zigzags the stages before it leave.
UNFOLD_ROUNDS = 8
#: A limb's tip is centred across the chain behind it only where that chain is straight: its last
#: two chords within arccos(0.98) = 11 degrees of each other (the capsule's: 0.9994 and 0.9999;
#: the bumps of libigl's bumpy, whose tips bend: 0.82-0.93).
TIP_STRAIGHT_COS = 0.98

# --- shape diameter function (sdf.py) ------------------------------------------------------------
#: Rays per vertex and full cone opening: Shapira et al. 2008's published defaults.
SDF_RAYS = 30
SDF_OPENING_DEGREES = 120.0
#: Rings of rays around the cone axis (sdf.cone_directions): 30 rays give the axis and 5 rings
#: of 5-6 rays at 12°, 24°, ... 60°. Measured: cylinder of radius r → 0.993·2r, sphere of radius R
#: → 0.964·2R (4 rings: 0.998, 0.943; 7 rings: 1.002, 0.954).
SDF_RINGS = 5
#: Centring weight W_C (in units of W_H⁰) that ``ContractionParams.with_sdf`` and the CLI's
#: ``--sdf`` use. The seed gives no value; measured on the C- and S-shaped extrusions and the
#: figures (benchmarks/sdf_quality.py).
SDF_WC = 4.0
#: ContractionParams.with_sdf's iteration budget: with the centring term a wall contracts into
#: its medial sheet, whose area then falls by under 1% an iteration (the generated C-shaped wall:
#: 0.634, 0.631, ..., 0.610 after 8, 0.591 after 16), and the sheet's complex gains holes.
SDF_MAX_ITERATIONS = 8

# --- skeleton sheets (sheet.py) ------------------------------------------------------------------
#: Contracted neighbours whose original normals decide whether a vertex lies on a two-sided sheet.
SHEET_NEIGHBOURS = 16
#: Their normals form two antipodal bundles when the largest eigenvalue of their second moment is
#: at least this fraction of its trace (a circle of normals around a tube gives 1/2) ...
SHEET_ALIGNMENT = 0.85
#: ... and their mean is at most this long (one side alone gives about 1).
SHEET_BALANCE = 0.5
#: Connected pieces of sheet vertices smaller than this, or than this fraction of all vertices,
#: are left to the curve skeleton: small patches where a tube or junction flattened locally
#: (tendocat's twirl: seven patches of 50-150 vertices) cut holes in the surface that the
#: surgery turns into spurious loops.
SHEET_MIN_VERTICES = 50
SHEET_MIN_FRACTION = 0.05
#: Spacing of sheet nodes, in the graph's normalised frame (RMS radius 1).
SHEET_CELL = 0.2
#: SDF grouping (seed eq. 8) merges only nodes whose vertices, in contracted space, still spread
#: across the curve (RMS, the middle principal axis) over more than this fraction of SDF/2: the
#: parts that did not contract.
GROUP_SPREAD = 0.25
#: pipeline.uncontracted: a node whose contracted vertices spread across the curve by more than
#: this fraction of its radius did not contract to a curve there.
UNCONTRACTED_SPREAD = 0.25
#: Reliable mapping (visibility.py): nearest skeleton nodes tried for a vertex that does not see
#: its own node.
VISIBLE_CANDIDATES = 8

#: Slots gathered per trip of :func:`jaxskel.laplacian.gather_sum`'s loop.
GATHER_CHUNK = 4
