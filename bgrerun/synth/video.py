"""Simple images of a simulated scene, as its true camera saw them, and a mask per segment.

Each frame is drawn from the ground truth (the true camera and every body's true motion):
a dark backdrop, each moving object as a filled box (the rectangle its projected points
span, farther objects first) and every body's points as small squares, nearest on top.
The mask is a label image of the same frame: the background's label everywhere the
background is visible, each object's over its box and its points, and each background
point's label on its own squares (value ``v``: the ``v``-th segment in the recording's
order, ``readers.images``). Pixels follow OpenCV / ROS: ``u = fx X/Z + cx`` in the camera's
optical frame (x right, y down, z forward), which is how the scenes' cameras are oriented.

Cheap by design: a frame is a few numpy fills and one JPEG encode (Pillow, which comes with
``rerun-sdk``), and frames are only made when a writer asks for them.
"""

from __future__ import annotations

import io
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from bgrerun.synth.scene import Scene
from bgrerun.synth.writers import Video
from readers.records import CameraIntrinsics

U8 = NDArray[np.uint8]
F64 = NDArray[np.float64]

#: Colours of the video itself: muted, unlike the report's, so that the points a report
#: projects onto it stand out from the ones drawn in it.
BACKDROP = (28, 30, 36)
BACKGROUND_POINTS = (150, 140, 100)
OBJECT_COLOURS = ((170, 110, 60), (80, 120, 150), (70, 130, 90), (150, 140, 60),
                  (140, 90, 120), (150, 80, 50))
#: Half the side of a drawn point's square, pixels (a point is 3x3 pixels).
POINT_HALF = 1
NEAR = 1e-3


def label_order(scene: Scene) -> list[str]:
    """Segments in the order their mask labels count (``readers.images``): by first stamp,
    ties by name."""
    segs = [s for s in scene.recording.segments if s.frames]
    segs.sort(key=lambda s: (int(s.stamps_ns[0]), s.name))
    return [s.name for s in segs]


def default_intrinsics(width: int = 640, height: int = 480) -> CameraIntrinsics:
    """A distortion-free camera with about 70 degrees of horizontal field of view."""
    f = 0.7 * width
    return CameraIntrinsics(width=width, height=height, fx=f, fy=f, cx=(width - 1) / 2.0,
                            cy=(height - 1) / 2.0, model="plumb_bob",
                            distortion=(0.0, 0.0, 0.0, 0.0, 0.0), frame_id="camera")


class SceneRenderer:
    """Draws frame ``i`` of a scene (one frame cached: a writer asks for its image and its
    mask in turn)."""

    def __init__(self, scene: Scene, intrinsics: CameraIntrinsics | None = None, *,
                 quality: int = 85) -> None:
        self.scene = scene
        self.intr = intrinsics or default_intrinsics()
        self.quality = quality
        order = label_order(scene)
        self.labels = {name: i + 1 for i, name in enumerate(order)}
        self.background = scene.truth.background
        cam = scene.camera
        self.r_cam = Rotation.from_quat(cam.quat_xyzw).as_matrix()
        self.c_cam = cam.position
        self.bodies = [b for b in scene.bodies if b.name in self.labels]
        self.r_body = [Rotation.from_quat(b.quat_xyzw).as_matrix() for b in self.bodies]
        # the points each reconstruction kept (its segment's points, noise-free)
        self.points = [b.points_body[scene.kept_points[b.name]]
                       if b.name in scene.kept_points else b.points_body for b in self.bodies]
        colours: dict[str, tuple[int, int, int]] = {}
        j = 0
        for b in self.bodies:
            if b.name == self.background:
                colours[b.name] = BACKGROUND_POINTS
            else:
                colours[b.name] = OBJECT_COLOURS[j % len(OBJECT_COLOURS)]
                j += 1
        self.colours = colours
        h, w = self.intr.height, self.intr.width
        rows = np.linspace(1.0, 0.6, h, dtype=np.float64)[:, None, None]
        self.backdrop = np.clip(np.array(BACKDROP, dtype=np.float64) * rows
                                * np.ones((1, w, 1)), 0, 255).astype(np.uint8)
        self._cached: tuple[int, U8, U8] | None = None

    @property
    def frames(self) -> int:
        return int(self.scene.camera.stamps_ns.shape[0])

    def project(self, i: int, body: int) -> tuple[F64, F64]:
        """Pixel positions ``(P, 2)`` and depths ``(P,)`` of a body's points at frame ``i``
        (every point; depth <= 0 behind the camera)."""
        b = self.bodies[body]
        world = self.points[body] @ self.r_body[body][i].T + b.position[i]
        cam = (world - self.c_cam[i]) @ self.r_cam[i]
        z = cam[:, 2]
        safe = np.where(z > NEAR, z, 1.0)
        uv = np.stack([self.intr.fx * cam[:, 0] / safe + self.intr.cx,
                       self.intr.fy * cam[:, 1] / safe + self.intr.cy], axis=1)
        return uv, z

    def draw(self, i: int) -> tuple[U8, U8]:
        """Frame ``i``: ``(H, W, 3)`` RGB and its ``(H, W)`` label mask."""
        if self._cached is not None and self._cached[0] == i:
            return self._cached[1], self._cached[2]
        h, w = self.intr.height, self.intr.width
        img = self.backdrop.copy()
        mask = np.zeros((h, w), dtype=np.uint8)
        boxes: list[tuple[float, int, int, int, int, int]] = []
        pts_uv: list[F64] = []
        pts_z: list[F64] = []
        pts_body: list[NDArray[np.int64]] = []
        for j, b in enumerate(self.bodies):
            # drawn whether or not its reconstruction tracked it then: it is there
            if self.points[j].shape[0] == 0:
                continue
            uv, z = self.project(i, j)
            front = z > NEAR
            if b.name == self.background:
                mask[:] = self.labels[b.name]
            elif front.sum() >= 2:
                u0, v0 = np.floor(uv[front].min(axis=0)).astype(int)
                u1, v1 = np.ceil(uv[front].max(axis=0)).astype(int)
                u0, u1 = max(u0 - 2, 0), min(u1 + 2, w - 1)
                v0, v1 = max(v0 - 2, 0), min(v1 + 2, h - 1)
                if u0 <= u1 and v0 <= v1:
                    boxes.append((float(np.median(z[front])), j, u0, v0, u1, v1))
            pts_uv.append(uv[front])
            pts_z.append(z[front])
            pts_body.append(np.full(int(front.sum()), j, dtype=np.int64))
        for _depth, j, u0, v0, u1, v1 in sorted(boxes, reverse=True):
            c = np.array(self.colours[self.bodies[j].name], dtype=np.float64)
            img[v0 : v1 + 1, u0 : u1 + 1] = (0.35 * c + 0.65 * np.array(BACKDROP)).astype(
                np.uint8)
            img[v0 : v1 + 1, [u0, u1]] = c.astype(np.uint8)
            img[[v0, v1], u0 : u1 + 1] = c.astype(np.uint8)
            mask[v0 : v1 + 1, u0 : u1 + 1] = self.labels[self.bodies[j].name]
        if pts_uv:
            uv = np.concatenate(pts_uv)
            z = np.concatenate(pts_z)
            who = np.concatenate(pts_body)
            order = np.argsort(-z, kind="stable")  # far first, near drawn over them
            px = np.rint(uv[order]).astype(np.int64)
            who = who[order]
            colours = np.array([self.colours[b.name] for b in self.bodies], dtype=np.uint8)
            labels = np.array([self.labels[b.name] for b in self.bodies], dtype=np.uint8)
            for du in range(-POINT_HALF, POINT_HALF + 1):
                for dv in range(-POINT_HALF, POINT_HALF + 1):
                    u = px[:, 0] + du
                    v = px[:, 1] + dv
                    ok = (u >= 0) & (u < w) & (v >= 0) & (v < h)
                    # numpy assigns repeated indices in order: the last (nearest) wins
                    img[v[ok], u[ok]] = colours[who[ok]]
                    mask[v[ok], u[ok]] = labels[who[ok]]
        self._cached = (i, img, mask)
        return img, mask

    def jpeg(self, i: int) -> bytes:
        """Frame ``i`` as JPEG bytes."""
        from PIL import Image

        img, _ = self.draw(i)
        buf = io.BytesIO()
        Image.fromarray(img).save(buf, format="JPEG", quality=self.quality)
        return buf.getvalue()

    def mask(self, i: int) -> U8:
        """Frame ``i``'s label mask."""
        return self.draw(i)[1]

    def rgb(self, i: int) -> U8:
        """Frame ``i`` as raw RGB."""
        return self.draw(i)[0]

    def video(self, *, masks: bool = True, topics: Sequence[str] | None = None,
              raw: bool = False, mask_png: bool = False) -> Video:
        """A :class:`bgrerun.synth.writers.Video` of the whole scene (``topics``: image, camera
        info and mask topics, default ``/camera/image/compressed`` (``/camera/image_raw``
        when ``raw``), ``/camera/camera_info``, ``/camera/mask``); ``raw``: raw ``rgb8``
        frames instead of JPEG; ``mask_png``: PNG masks instead of raw ``mono8``."""
        first = "/camera/image_raw" if raw else "/camera/image/compressed"
        names = tuple(topics) if topics else (first, "/camera/camera_info", "/camera/mask")
        return Video(stamps_ns=self.scene.camera.stamps_ns.astype(np.int64),
                     intrinsics=self.intr, image=self.jpeg,
                     mask=self.mask if masks else None, raw=self.rgb if raw else None,
                     mask_png=mask_png, image_topic=names[0], info_topic=names[1],
                     mask_topic=names[2], frame_id=self.intr.frame_id)


def scene_video(scene: Scene, intrinsics: CameraIntrinsics | None = None, *,
                masks: bool = True) -> Video:
    """The images, intrinsics and masks of ``scene`` to pass to ``write_recording``."""
    return SceneRenderer(scene, intrinsics).video(masks=masks)
