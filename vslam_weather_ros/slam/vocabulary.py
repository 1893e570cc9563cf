"""A DBoW2 ORB vocabulary in ORB-SLAM's text format, trained on renders of another world seed.

ORB-SLAM3 needs a bag-of-words vocabulary (``ORBvoc.txt``) to track at all: matching against
the reference keyframe and triangulating new points go through the word tree, relocalisation
and loop closing through the word weights.  None ships with ``orbslam3-python`` and the
official file cannot be downloaded here, so this module builds one the way DBoW2 does:
hierarchical k-majority clustering (k-means with Hamming distance and bitwise-majority
centroids, k-means++ seeding) of ORB descriptors, ``levels`` deep, with TF-IDF weights on the
leaves (``log(N images / images containing the word)``).  The images are renders along the
routes of a *different world seed* than the sequences being tracked, so the words cannot have
memorised the very places a loop closure would match.

The text format (``TemplatedVocabulary::loadFromTextFile`` of ORB-SLAM2/3)::

    k L scoring weighting                  first line; 0 0 = L1 norm, TF-IDF
    parent is_leaf d0 ... d31 weight       one line per node but the (implicit) root, node ids
                                           1, 2, ... in file order, so parents come first

and no newline after the last node: the loader reads ``while (!f.eof())`` and would turn an
empty last line into a node.  The loader reserves ``(k^(L+1) - 1) / (k - 1)`` nodes and keeps
pointers into that array, so no node may have more than k children nor lie deeper than L.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
import hashlib
import json
import os
from pathlib import Path
import time
from typing import Callable, Iterator, Sequence

import numpy as np

from vslam_weather_ros.errors import ParameterError
from vslam_weather_ros.paths import cache_root
from vslam_weather_ros.sim.code_digest import world_code_digest

#: Bumped whenever training or the file layout changes (part of the cache key).
TRAINING_VERSION = 1
DESCRIPTOR_BYTES = 32


@dataclass(frozen=True)
class VocabularyParams:
    """What decides a vocabulary; equal parameters give a byte-identical file.

    Attributes:
        k: branching factor (DBoW2 allows 2-20; ORB-SLAM's own file has 10).
        levels: depth L (1-10); up to k^L words.
        world_seed: seed of the worlds the training renders come from; keep it different
            from the seed of the sequences to track (0 by default).
        worlds: which worlds' routes to render.
        pairs_per_world: stereo pairs rendered per world, evenly spaced along its route (left
            and right both train).
        width, height: render size (the paper's rig at that resolution).
        features: ORB features per image (ORB-SLAM3's settings: 1200, 8 levels, 1.2).
        cluster_seed: seed of the k-means++ seeding.
        max_iterations: k-majority iterations per node (stops earlier once stable).
    """

    k: int = 10
    levels: int = 5
    world_seed: int = 1
    worlds: tuple[str, ...] = ('urban', 'terrain')
    pairs_per_world: int = 100
    width: int = 800
    height: int = 600
    features: int = 1200
    cluster_seed: int = 0
    max_iterations: int = 10

    def __post_init__(self) -> None:
        if not 2 <= self.k <= 20:
            raise ParameterError(f'vocabulary k={self.k}: DBoW2 accepts 2..20')
        if not 1 <= self.levels <= 10:
            raise ParameterError(f'vocabulary levels={self.levels}: DBoW2 accepts 1..10')
        if self.pairs_per_world < 1 or not self.worlds:
            raise ParameterError('vocabulary: need at least one world and one pair per world')
        if self.features < 10 or self.max_iterations < 1:
            raise ParameterError('vocabulary: features must be >= 10, max_iterations >= 1')
        if self.world_seed < 0:
            raise ParameterError(f'vocabulary world_seed={self.world_seed}: must be >= 0')

    def cache_name(self) -> str:
        """File name under the cache folder: readable parameters + a digest of everything."""
        blob = json.dumps({**asdict(self), 'training_version': TRAINING_VERSION,
                           'world_code': world_code_digest()}, sort_keys=True)
        digest = hashlib.sha256(blob.encode()).hexdigest()[:12]
        return f'orbvoc_k{self.k}_L{self.levels}_seed{self.world_seed}_{digest}.txt'


def cache_dir() -> Path:
    """``$XDG_CACHE_HOME/vslam_weather_ros/vocabulary`` (``~/.cache/...``)."""
    return cache_root('vocabulary')


# --------------------------------------------------------------------------- Hamming maths

def _as_words(desc: np.ndarray) -> np.ndarray:
    """(n, 32) uint8 -> (n, 4) uint64 view, so a popcount covers 64 bits at a time."""
    return np.ascontiguousarray(desc, dtype=np.uint8).view(np.uint64)


def hamming(desc_words: np.ndarray, centre_words: np.ndarray, chunk: int = 65536) -> np.ndarray:
    """(n, k) Hamming distances between (n, 4) and (k, 4) uint64 descriptor views."""
    out = np.empty((len(desc_words), len(centre_words)), np.uint16)
    for start in range(0, len(desc_words), chunk):
        block = desc_words[start:start + chunk, None, :] ^ centre_words[None, :, :]
        out[start:start + chunk] = np.bitwise_count(block).sum(axis=2, dtype=np.uint16)
    return out


def majority(desc: np.ndarray) -> np.ndarray:
    """Bitwise-majority centroid of (m, 32) uint8 descriptors (DBoW2 FORB::meanValue).

    A bit is set when at least half the members have it (``2 * count >= m``).
    """
    counts = np.unpackbits(desc, axis=1).sum(axis=0, dtype=np.int64)
    return np.packbits((2 * counts >= len(desc)).astype(np.uint8))


# --------------------------------------------------------------------------- clustering

@dataclass
class _Tree:
    """Nodes in breadth-first order; node 0 is the root (never written)."""

    parents: list[int] = field(default_factory=lambda: [-1])
    descriptors: list[np.ndarray] = field(
        default_factory=lambda: [np.zeros(DESCRIPTOR_BYTES, np.uint8)])
    children: list[list[int]] = field(default_factory=lambda: [[]])

    def add(self, parent: int, descriptor: np.ndarray) -> int:
        self.parents.append(parent)
        self.descriptors.append(descriptor)
        self.children.append([])
        self.children[parent].append(len(self.parents) - 1)
        return len(self.parents) - 1


def _kmeanspp(words: np.ndarray, k: int, rng: np.random.Generator) -> np.ndarray:
    """Indices of k seeds, each drawn with probability proportional to its distance (DBoW2)."""
    chosen = [int(rng.integers(len(words)))]
    min_dist = hamming(words, words[chosen]).min(axis=1).astype(np.float64)
    while len(chosen) < k:
        total = min_dist.sum()
        if total <= 0:
            break  # every descriptor equals a seed already
        pick = int(np.searchsorted(np.cumsum(min_dist), rng.random() * total, side='right'))
        pick = min(pick, len(words) - 1)
        chosen.append(pick)
        min_dist = np.minimum(min_dist, hamming(words, words[[pick]])[:, 0])
    return np.asarray(chosen)


def _majorities(bits: np.ndarray, labels: np.ndarray, k: int) -> np.ndarray:
    """Majority centroid of every non-empty label group, in label order.

    ``bits`` is the (n, 256) uint8 unpacked descriptors, unpacked once per node.
    """
    out = []
    for c in range(k):
        members = bits[labels == c]
        if len(members):
            counts = members.sum(axis=0, dtype=np.int32)
            out.append(np.packbits((2 * counts >= len(members)).astype(np.uint8)))
    return np.stack(out)


def k_majority(desc: np.ndarray, k: int, rng: np.random.Generator,
               max_iterations: int) -> tuple[np.ndarray, np.ndarray]:
    """Cluster (n, 32) descriptors into at most k groups; returns (centres, labels).

    Empty groups are dropped (their centre would describe nothing).
    """
    words = _as_words(desc)
    bits = np.unpackbits(desc, axis=1)
    centres = desc[_kmeanspp(words, k, rng)]
    labels = None
    for _ in range(max_iterations):
        new = hamming(words, _as_words(centres)).argmin(axis=1)
        if labels is not None and np.array_equal(new, labels):
            break
        labels = new
        centres = _majorities(bits, labels, len(centres))
    labels = hamming(words, _as_words(centres)).argmin(axis=1)
    return centres, labels


def build_tree(desc: np.ndarray, k: int, levels: int, *, seed: int = 0,
               max_iterations: int = 10) -> _Tree:
    """Hierarchical k-majority tree over (n, 32) uint8 descriptors, breadth first.

    As DBoW2's ``HKmeansStep``: a group of at most k descriptors gets one child per
    descriptor; a child holding one descriptor, or at depth ``levels``, is a leaf (a word).
    """
    rng = np.random.default_rng(seed)
    tree = _Tree()
    queue: list[tuple[int, int, np.ndarray]] = [(0, 0, np.arange(len(desc)))]
    head = 0
    while head < len(queue):
        node, level, members = queue[head]
        head += 1
        if len(members) <= k:
            for d in desc[members]:
                tree.add(node, d)
            continue
        centres, labels = k_majority(desc[members], k, rng, max_iterations)
        for c, centre in enumerate(centres):
            child = tree.add(node, centre)
            sub = members[labels == c]
            if level + 1 < levels and len(sub) > 1:
                queue.append((child, level + 1, sub))
    return tree


def _child_table(tree: _Tree, k: int) -> tuple[np.ndarray, np.ndarray]:
    """(nodes, k) child ids (-1 = none) and (nodes, k, 4) their uint64 descriptor views."""
    n = len(tree.parents)
    ids = np.full((n, k), -1, np.int64)
    for node, kids in enumerate(tree.children):
        ids[node, :len(kids)] = kids
    all_desc = _as_words(np.stack(tree.descriptors))
    return ids, all_desc[np.maximum(ids, 0)]


def transform(tree: _Tree, desc: np.ndarray, k: int,
              table: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """Leaf node id of each descriptor: descend to the nearest child, as DBoW2's transform."""
    ids, child_desc = table if table is not None else _child_table(tree, k)
    words = _as_words(desc)
    node = np.zeros(len(desc), np.int64)
    for _ in range(64):  # deeper than any DBoW2 tree; stops at the leaves
        inner = np.flatnonzero(ids[node, 0] >= 0)
        if not len(inner):
            return node
        for start in range(0, len(inner), 65536):
            part = inner[start:start + 65536]
            cand = child_desc[node[part]]                  # (m, k, 4)
            dist = np.bitwise_count(cand ^ words[part, None, :]).sum(axis=2, dtype=np.int32)
            dist[ids[node[part]] < 0] = np.iinfo(np.int32).max
            node[part] = ids[node[part], dist.argmin(axis=1)]
    raise AssertionError('vocabulary tree deeper than 64 levels')


def idf_weights(tree: _Tree, per_image: Sequence[np.ndarray], k: int) -> np.ndarray:
    """Node weights: ``log(N / n_i)`` on leaves seen in n_i of the N images, else 0 (DBoW2)."""
    leaves = transform(tree, np.concatenate(per_image), k)
    image_of = np.repeat(np.arange(len(per_image)), [len(d) for d in per_image])
    pairs = np.unique(image_of * len(tree.parents) + leaves)  # (image, word) once each
    seen = np.bincount(pairs % len(tree.parents), minlength=len(tree.parents))
    weights = np.zeros(len(tree.parents))
    hit = seen > 0
    weights[hit] = np.log(len(per_image) / seen[hit])
    return weights


def vocabulary_text(tree: _Tree, weights: np.ndarray, k: int, levels: int) -> str:
    """The file's text; no trailing newline (ORB-SLAM would read it as one more node)."""
    lines = [f'{k} {levels} 0 0']
    for node in range(1, len(tree.parents)):
        leaf = 0 if tree.children[node] else 1
        desc = ' '.join(str(int(b)) for b in tree.descriptors[node])
        weight = f'{weights[node]:.9g}' if leaf else '0'
        lines.append(f'{tree.parents[node]} {leaf} {desc} {weight}')
    return '\n'.join(lines)


# --------------------------------------------------------------------------- reading back

@dataclass(frozen=True)
class VocabularyInfo:
    """What a vocabulary file holds (from its text, checked as ORB-SLAM's loader would)."""

    path: Path
    k: int
    levels: int
    scoring: int
    weighting: int
    nodes: int | None = None
    words: int | None = None


def read_header(path: Path | str) -> VocabularyInfo:
    """The first line of a text vocabulary, range-checked like ``loadFromTextFile``.

    Raises:
        ParameterError: not a readable DBoW2 text vocabulary (e.g. the binary ``.bin``).
    """
    path = Path(path)
    try:
        with path.open('rb') as f:
            first = f.readline(256)
    except OSError as err:
        raise ParameterError(f'vocabulary {path}: cannot read: {err.strerror or err}') from err
    try:
        k, levels, scoring, weighting = (int(v) for v in first.decode('ascii').split()[:4])
    except (UnicodeDecodeError, ValueError):
        raise ParameterError(f'vocabulary {path}: first line {first[:40]!r} is not '
                             f'"k L scoring weighting" (a DBoW2 text vocabulary such as '
                             f'ORBvoc.txt)') from None
    if not (0 <= k <= 20 and 1 <= levels <= 10 and 0 <= scoring <= 5 and 0 <= weighting <= 3):
        raise ParameterError(f'vocabulary {path}: header {k} {levels} {scoring} {weighting} is '
                             f'out of the ranges ORB-SLAM accepts')
    return VocabularyInfo(path, k, levels, scoring, weighting)


def read_vocabulary(path: Path | str) -> VocabularyInfo:
    """Parse a whole text vocabulary (small ones: tests, ``vocabulary --check``)."""
    info = read_header(path)
    text = Path(path).read_text()
    lines = text.split('\n')[1:]
    if lines and lines[-1] == '':
        raise ParameterError(f'vocabulary {path}: ends with a newline; ORB-SLAM would read the '
                             f'empty last line as a node')
    parents_seen = 1
    words = 0
    for n, line in enumerate(lines, start=2):
        fields = line.split()
        if len(fields) != 3 + DESCRIPTOR_BYTES:
            raise ParameterError(f'vocabulary {path}:{n}: {len(fields)} fields, expected '
                                 f'{3 + DESCRIPTOR_BYTES} (parent is_leaf 32 bytes weight)')
        parent, leaf = int(fields[0]), int(fields[1])
        if not 0 <= parent < parents_seen:
            raise ParameterError(f'vocabulary {path}:{n}: parent {parent} is not an earlier '
                                 f'node')
        if any(not 0 <= int(b) <= 255 for b in fields[2:-1]):
            raise ParameterError(f'vocabulary {path}:{n}: descriptor byte out of 0..255')
        float(fields[-1])
        words += leaf > 0
        parents_seen += 1
    return VocabularyInfo(info.path, info.k, info.levels, info.scoring, info.weighting,
                          nodes=parents_seen, words=words)


# --------------------------------------------------------------------------- training data

def orb_descriptors(gray: np.ndarray, features: int) -> np.ndarray:
    """(n, 32) uint8 ORB descriptors with ORB-SLAM3's pyramid (8 levels, 1.2, FAST 20)."""
    import cv2

    orb = cv2.ORB_create(nfeatures=features, scaleFactor=1.2, nlevels=8, edgeThreshold=19,
                         patchSize=31, fastThreshold=20)
    _, desc = orb.detectAndCompute(gray, None)
    return desc if desc is not None else np.zeros((0, DESCRIPTOR_BYTES), np.uint8)


def training_images(params: VocabularyParams) -> Iterator[np.ndarray]:
    """Grey images (left and right) evenly spaced along each world's route, clear weather.

    The route is driven once without rendering to learn its states; the chosen states are then
    replayed into one renderer (``Simulator.load_state``), so only the frames used are drawn.
    """
    import cv2

    from vslam_weather_ros.camera import StereoRig
    from vslam_weather_ros.sim.render import StereoFrameBuffers
    from vslam_weather_ros.sim.simulator import SimConfig, Simulator

    rig = StereoRig.paper(params.width, params.height)
    for world in params.worlds:
        sim = Simulator(SimConfig(world=world, seed=params.world_seed, rig=rig, render=False))
        states = [sim.state() for _ in sim.frames()]
        renderer = sim.build_renderer()
        buffers = StereoFrameBuffers.allocate(rig.width, rig.height)
        picks = np.unique(np.linspace(0, len(states) - 1, params.pairs_per_world).round()
                          .astype(int))
        try:
            for i in picks:
                sim.load_state(states[i])
                renderer.render(sim.data, buffers)
                for rgb in (buffers.left_rgb, buffers.right_rgb):
                    yield cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
        finally:
            renderer.close()
            sim.close()


@dataclass(frozen=True)
class TrainingResult:
    path: Path
    images: int
    descriptors: int
    nodes: int
    words: int
    render_s: float
    cluster_s: float


def train(params: VocabularyParams, out: Path | str, *,
          images: Callable[[VocabularyParams], Iterator[np.ndarray]] = training_images,
          progress: Callable[[str], None] | None = None) -> TrainingResult:
    """Render, extract, cluster, weigh and write ``out`` (via a temporary name)."""
    say = progress or (lambda _msg: None)
    t0 = time.perf_counter()
    per_image = [orb_descriptors(img, params.features) for img in images(params)]
    per_image = [d for d in per_image if len(d)]
    if not per_image:
        raise ParameterError('vocabulary: the training renders have no ORB features')
    desc = np.concatenate(per_image)
    t1 = time.perf_counter()
    say(f'{len(per_image)} images, {len(desc)} descriptors ({t1 - t0:.1f} s); clustering '
        f'k={params.k} L={params.levels}')
    tree = build_tree(desc, params.k, params.levels, seed=params.cluster_seed,
                      max_iterations=params.max_iterations)
    weights = idf_weights(tree, per_image, params.k)
    text = vocabulary_text(tree, weights, params.k, params.levels)
    t2 = time.perf_counter()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f'.{out.name}.partial-{os.getpid()}')
    tmp.write_text(text)
    tmp.replace(out)
    words = sum(1 for kids in tree.children[1:] if not kids)
    return TrainingResult(out, len(per_image), len(desc), len(tree.parents), words,
                          t1 - t0, t2 - t1)


def ensure_vocabulary(params: VocabularyParams | None = None, *,
                      progress: Callable[[str], None] | None = None) -> Path:
    """The cached vocabulary for ``params``, trained first when it is not cached yet."""
    params = params or VocabularyParams()
    path = cache_dir() / params.cache_name()
    if path.is_file():
        return path
    return train(params, path, progress=progress).path


def resolve_vocabulary(user_path: str | None, params: VocabularyParams | None = None, *,
                       progress: Callable[[str], None] | None = None) -> Path:
    """A user's ``ORBvoc.txt`` (checked) when given, else our cached/trained one."""
    if user_path:
        path = Path(user_path).expanduser()
        if not path.is_file():
            raise ParameterError(f'--vocabulary {path}: no such file')
        read_header(path)
        return path
    return ensure_vocabulary(params, progress=progress)


def expected_node_bound(k: int, levels: int) -> int:
    """Nodes ORB-SLAM reserves, root included (a tree larger than this would corrupt it)."""
    return (k ** (levels + 1) - 1) // (k - 1)


__all__ = ['VocabularyParams', 'ensure_vocabulary', 'resolve_vocabulary', 'train',
           'read_header', 'read_vocabulary', 'build_tree', 'hamming', 'majority',
           'expected_node_bound', 'cache_dir']
