"""Vision on synthetic frames with known sub-pixel answers: point-sampled (like offsamples=0)
and supersampled (anti-aliased) disks and tubes, noise, occlusion, crossings, bad input."""
from __future__ import annotations

import numpy as np
import pytest
import cv2
from scipy.spatial import cKDTree

from stereo_servo.errors import VisionError
from stereo_servo.vision import (
    DEFAULT_VISION_CONFIG, TipTracker, capture_contours, extract_contour, merge_contours, segment_tip,
)

TIP=(255,25,25); TUBE=(25,230,25); BG=(51,51,51); GREY=(178,178,178)

def dense_curve(pts, spacing=0.05, closed=False):
    pts=np.asarray(pts,float)
    if closed: pts=np.vstack([pts,pts[:1]])
    seg=np.linalg.norm(np.diff(pts,axis=0),axis=1); s=np.r_[0,np.cumsum(seg)]
    n=int(s[-1]/spacing)+2; ss=np.linspace(0,s[-1],n)
    return np.column_stack([np.interp(ss,s,pts[:,0]),np.interp(ss,s,pts[:,1])])

def render(W=640,H=480,tip=None,curve=None,tube_r=1.2,ss=1,noise=0.0,tip_front=True,occluders=(),rng=None,bg=BG,cap=None):
    """Point-sampled (ss=1, like offsamples=0) or supersampled (ss>1) synthetic frame.
    tip=(u,v,R); curve=dense (M,2); occluders: list of polygons (K,2) in grey drawn on top.
    cap: None draws an open curve's ends round (a hemispherical cap); a number c in [0, 1]
    draws them as a flat cap seen at an angle, a half-ellipse reaching c·tube_r past the end."""
    acc=np.zeros((H,W,3)); 
    offs=(np.arange(ss)+0.5)/ss-0.5
    band=np.zeros((H,W),np.uint8)
    if curve is not None:
        cv2.polylines(band,[np.round(curve).astype(np.int32)],False,1,thickness=int(2*tube_r+5))
        tree=cKDTree(curve)
    by,bx=np.nonzero(band)
    for oy in offs:
        for ox in offs:
            img=np.empty((H,W,3)); img[:]=bg
            yy,xx=np.mgrid[0:H,0:W].astype(float); xx+=ox; yy+=oy
            tube=np.zeros((H,W),bool)
            if curve is not None and bx.size:
                q=np.column_stack([bx+ox,by+oy])
                d,i=tree.query(q); inside=d<tube_r
                if cap is not None:  # beyond an end: inside the half-ellipse of the flat cap
                    for j,k in ((0,1),(len(curve)-1,len(curve)-2)):
                        t=curve[j]-curve[k]; t/=np.linalg.norm(t)
                        u=(q-curve[j])@t; v=(q-curve[j])@np.array([-t[1],t[0]])
                        past=(i==j)&(u>0)
                        inside[past]=(np.abs(v[past])<tube_r)&(u[past]<cap*tube_r*np.sqrt(np.clip(1-(v[past]/tube_r)**2,0,1)))
                tube[by[inside],bx[inside]]=True
            disk=np.zeros((H,W),bool)
            if tip is not None:
                disk=(xx-tip[0])**2+(yy-tip[1])**2<tip[2]**2
            if tip_front:
                img[tube]=TUBE; img[disk]=TIP
            else:
                img[disk]=TIP; img[tube]=TUBE
            for poly in occluders:
                m=np.zeros((H*1,W),np.uint8)
                # polygon test at sample points via matplotlib-free approach: cv2.pointPolygonTest is slow; use fillPoly at 16x? use path
                from matplotlib.path import Path
                pm=Path(poly).contains_points(np.column_stack([xx.ravel(),yy.ravel()])).reshape(H,W)
                img[pm]=GREY
            acc+=img
    acc/=ss*ss
    if noise>0:
        rng=rng or np.random.default_rng(0)
        acc=acc+rng.normal(0,noise,acc.shape)
    return np.clip(np.round(acc),0,255).astype(np.uint8)

def seg_dist(pts, curve):
    """distance of pts to dense curve polyline (point-to-segment)."""
    a=curve[:-1]; b=curve[1:]; tree=cKDTree((a+b)/2)
    d0,_=tree.query(pts,k=min(8,len(a)))
    _,idx=tree.query(pts,k=min(8,len(a)))
    A=a[idx]; B=b[idx]; AB=B-A; L2=np.maximum((AB**2).sum(-1),1e-12)
    t=np.clip(((pts[:,None]-A)*AB).sum(-1)/L2,0,1)
    return np.linalg.norm(pts[:,None]-A-t[...,None]*AB,axis=-1).min(1)

def evaluate(obs, curve, visible=None, cover_tol=1.0):
    """max vertex distance to curve, coverage of visible curve length."""
    if not obs.pieces: return np.inf, 0.0
    V=np.vstack([p.vertices for p in obs.pieces])
    dmax=seg_dist(V,curve).max()
    dense=np.vstack([_dense_piece(p) for p in obs.pieces])
    d=seg_dist(curve, dense) if len(dense)>1 else np.full(len(curve),np.inf)
    vis=np.ones(len(curve),bool) if visible is None else visible
    seg=np.linalg.norm(np.diff(curve,axis=0),axis=1)
    cov=(d[:-1]<=cover_tol)&vis[:-1]
    return dmax, (seg*cov).sum()/(seg*vis[:-1]).sum()

def _dense_piece(p):
    v=p.vertices
    if p.closed: v=np.vstack([v,v[:1]])
    return dense_curve(v,0.25)


# ---------------------------------------------------------------------------------------
def _tube_cases():
    t = np.linspace(0, 2 * np.pi, 2000)[:-1]
    tt = np.linspace(0, 6 * np.pi, 3000)
    return {
        "line": (dense_curve([[120.3, 80.7], [520.2, 390.1]]), False),
        "line_steep": (dense_curve([[300.3, 60.7], [310.2, 420.1]]), False),
        "line_horizontal": (dense_curve([[100.3, 200.25], [540.2, 200.25]]), False),
        "ellipse": (dense_curve(np.column_stack([320.4 + 150 * np.cos(t), 240.2 + 110 * np.sin(t)]), closed=True), True),
        "small_ellipse": (dense_curve(np.column_stack([320.4 + 40 * np.cos(t), 240.2 + 30 * np.sin(t)]), closed=True), True),
        "self_crossing": (dense_curve(np.column_stack([100 + 20 * tt + 60 * np.cos(tt), 240 + 100 * np.sin(tt)])), False),
    }


CASES = _tube_cases()


@pytest.mark.parametrize("ss,noise", [(1, 0.0), (1, 3.0), (4, 3.0)])
def test_tip_centre_whole_disk(ss, noise):
    rng = np.random.default_rng(1)
    errs = []
    for _ in range(25):
        c = np.array([rng.uniform(20, 620), rng.uniform(20, 460)])
        R = rng.uniform(4.5, 7.0)
        obs = segment_tip(render(tip=(c[0], c[1], R), ss=ss, noise=noise, rng=rng))
        assert obs.visible and not obs.partial and obs.method == "moments" and obs.arc_deg == 360.0
        errs.append(np.linalg.norm(obs.center_px - c))
    errs = np.array(errs)
    assert np.median(errs) <= 0.15 and errs.max() <= 0.3, errs.round(3)


@pytest.mark.parametrize("tip_front", [True, False])
def test_tip_over_contour(tip_front):
    """The tube beside/under the tip (tip in front) or crossing in front of it."""
    rng = np.random.default_rng(2)
    errs = []
    for _ in range(20):
        c = np.array([rng.uniform(100, 540), rng.uniform(100, 380)])
        R = rng.uniform(4.5, 7.0)
        ang = rng.uniform(0, np.pi)
        d = np.array([np.cos(ang), np.sin(ang)])
        p = c + rng.uniform(-0.6, 0.6) * R * np.array([-d[1], d[0]])
        img = render(tip=(c[0], c[1], R), curve=dense_curve([p - 80 * d, p + 80 * d]), tip_front=tip_front, noise=3.0, rng=rng)
        obs = segment_tip(img)
        assert obs.visible
        assert obs.partial == (not tip_front)
        errs.append(np.linalg.norm(obs.center_px - c))
    assert max(errs) <= 0.5, np.round(errs, 3)


def test_tip_partly_hidden_by_arm_uses_tracked_radius():
    rng = np.random.default_rng(3)
    for _ in range(15):
        c = np.array([rng.uniform(100, 540), rng.uniform(100, 380)])
        R = rng.uniform(4.5, 7.0)
        tracker = TipTracker()
        whole = tracker.update(render(tip=(c[0], c[1], R), noise=3.0, rng=rng))
        assert whole.visible and not whole.partial
        ang = rng.uniform(0, 2 * np.pi)
        d = np.array([np.cos(ang), np.sin(ang)])
        n = np.array([-d[1], d[0]])
        x = rng.uniform(0.0, 0.5)
        p = c + x * R * d
        arm = np.array([p + 50 * n, p + 50 * n + 50 * d, p - 50 * n + 50 * d, p - 50 * n])
        obs = tracker.update(render(tip=(c[0], c[1], R), occluders=[arm], noise=3.0, rng=rng))
        assert obs.visible and obs.partial and obs.method == "circle_fit"
        # the outline seen: all but the arc beyond the occluder's edge, 360° − 2 acos(x)
        assert abs(obs.arc_deg - (360.0 - 2 * np.degrees(np.arccos(x)))) < 30.0, (x, obs.arc_deg)
        assert np.linalg.norm(obs.center_px - c) <= 0.5


def test_tip_seen_mostly_is_fitted_with_its_own_radius_not_a_stale_hint():
    """A tip partly hidden long enough for its depth to change: the tracker's radius hint (its
    last whole view) is 4 % off. Most of the outline is seen, so the tip is measured with its
    own fitted radius, over that whole arc, and that radius becomes the hint. (With the stale
    hint, a fixed-radius fit keeps only part of the outline: at 1280×960 a rendered episode
    lost the tip that way.)"""
    rng = np.random.default_rng(5)
    for k in range(12):
        c = np.array([rng.uniform(100, 540), rng.uniform(100, 380)])
        R = rng.uniform(9.0, 12.0)  # a 1280×960 tip
        ang = rng.uniform(0, 2 * np.pi)
        d = np.array([np.cos(ang), np.sin(ang)])
        n = np.array([-d[1], d[0]])
        p = c + 0.8 * R * d  # hides the cap beyond 0.8 R: 360° − 2 acos(0.8) ≈ 286° seen
        arm = np.array([p + 50 * n, p + 50 * n + 50 * d, p - 50 * n + 50 * d, p - 50 * n])
        tracker = TipTracker()
        tracker.last_center_px = c + 0.5
        tracker.last_radius_px = R * (1.04 if k % 2 else 0.96)
        obs = tracker.update(render(tip=(c[0], c[1], R), occluders=[arm], noise=3.0, ss=4, rng=rng))
        assert obs.visible and obs.partial and obs.method == "circle_fit"
        assert obs.arc_deg > 270.0, obs.arc_deg
        assert abs(obs.radius_px - R) < 0.15 and np.linalg.norm(obs.center_px - c) <= 0.15, (obs.radius_px, R)
        assert tracker.last_radius_px == pytest.approx(obs.radius_px)


def test_tip_mostly_hidden_is_not_invented():
    c, R = np.array([300.2, 200.7]), 6.0
    arm = np.array([[c[0] - 3.0, 0], [640, 0], [640, 480], [c[0] - 3.0, 480]])  # hides all but a sliver
    obs = segment_tip(render(tip=(c[0], c[1], R), occluders=[arm]))
    assert obs.found_pixels and obs.partial and not obs.visible and obs.center_px is None


def test_no_tip():
    obs = segment_tip(render(curve=CASES["line"][0]))
    assert not obs.visible and obs.center_px is None and not obs.found_pixels


def test_tip_cut_by_border_is_flagged():
    obs = segment_tip(render(tip=(2.3, 200.4, 6.0)))
    assert obs.partial and obs.touches_border
    if obs.visible:
        assert np.linalg.norm(obs.center_px - (2.3, 200.4)) <= 0.5


@pytest.mark.parametrize("name", list(CASES))
@pytest.mark.parametrize("ss,noise", [(1, 0.0), (1, 3.0), (4, 3.0)])
@pytest.mark.parametrize("tube_r", [1.05, 1.2])
def test_contour_centreline(name, ss, noise, tube_r):
    curve, closed = CASES[name]
    obs = extract_contour(render(curve=curve, tube_r=tube_r, ss=ss, noise=noise), closed_hint=closed)
    truth = np.vstack([curve, curve[:1]]) if closed else curve
    assert len(obs.pieces) == 1 and obs.pieces[0].closed == closed
    V = obs.pieces[0].vertices
    if not closed:  # the ends are judged on their own (below); the rest within 0.5 px
        s = np.r_[0, np.cumsum(np.linalg.norm(np.diff(V, axis=0), axis=1))]
        V = V[(s > obs.width_px) & (s < s[-1] - obs.width_px)]
    assert seg_dist(V, truth).max() <= 0.5
    assert evaluate(obs, truth)[1] >= 0.98
    if not closed:
        _assert_ends_at(obs, curve, ss)


def _end_errors(obs, curve, across_px):
    """Signed distances [px] of the extracted piece's two ends past the curve's true ends,
    along the curve's end tangents (negative: short of the end); the ends' offsets across
    the tangents are within ``across_px``."""
    V = obs.pieces[0].vertices
    if np.linalg.norm(V[0] - curve[0]) > np.linalg.norm(V[0] - curve[-1]):
        V = V[::-1]
    out = []
    for v, j, k in ((V[0], 0, 40), (V[-1], -1, -41)):
        t = curve[j] - curve[k]
        t = t / np.linalg.norm(t)
        out.append(float((v - curve[j]) @ t))
        assert abs((v - curve[j]) @ np.array([-t[1], t[0]])) <= across_px, (v, curve[j])
    return out


def _assert_ends_at(obs, curve, ss):
    """An open end is put within the bound its docstring states, ±0.22 widths (half the 0–0.43
    widths a flat cap seen at an angle, or a round one, reaches at the mask's half-mass
    edge), plus the edge's own error: 0.3 px anti-aliased (blur and noise), 0.75 px
    point-sampled, where the mask's edge falls on the pixel grid. Across the tangent an end
    lies within 0.5 px, as the rest of the centreline does (0.75 px point-sampled: the end
    is carried along its last chord, whose direction the grid tilts)."""
    bound = 0.2165 * obs.width_px + (0.3 if ss > 1 else 0.75)
    errs = _end_errors(obs, curve, 0.5 if ss > 1 else 0.75)
    assert max(abs(e) for e in errs) <= bound, (np.round(errs, 2), bound)


@pytest.mark.parametrize("cap", [0.0, 1.0])  # the two extremes of the reach
@pytest.mark.parametrize("tube_r", [1.2, 2.4])
def test_an_open_end_is_found_whatever_its_cap(cap, tube_r):
    """The rendered tube has flat caps: seen at an angle, the mask reaches 0 to a half-width
    past the curve's end (a round cap reaches a half-width). The end is found within the
    stated bound for all of them; trimming a fixed half-width (the old rule) left a flat cap
    seen side-on a half-width short, and a round cap's estimate shows no bias to one side."""
    rng = np.random.default_rng(11)
    for name in ("line", "line_steep", "line_horizontal"):
        curve = CASES[name][0]
        obs = extract_contour(render(curve=curve, tube_r=tube_r, ss=4, noise=3.0, rng=rng, cap=cap), closed_hint=False)
        assert len(obs.pieces) == 1
        _assert_ends_at(obs, curve, 4)


def test_contour_with_tip_over_it():
    curve, closed = CASES["ellipse"]
    tip = (curve[300, 0] + 1.0, curve[300, 1] - 0.5, 6.0)
    img = render(curve=curve, tip=tip, noise=3.0)
    obs = extract_contour(img, closed_hint=True)
    truth = np.vstack([curve, curve[:1]])
    visible = (truth[:, 0] - tip[0]) ** 2 + (truth[:, 1] - tip[1]) ** 2 > (tip[2] + 1.5) ** 2
    dmax, cov = evaluate(obs, truth, visible)
    assert dmax <= 0.5 and cov >= 0.98, (dmax, cov)
    assert segment_tip(img).visible


def test_contour_partly_hidden_and_merge_never_shrinks():
    curve, _ = CASES["line"]
    arm = np.array([[250, 0], [330, 0], [330, 480], [250, 480]])
    hidden = extract_contour(render(curve=curve, occluders=[arm]), closed_hint=False)
    assert len(hidden.pieces) == 2
    visible = (curve[:, 0] < 249) | (curve[:, 0] > 331)
    dmax, cov = evaluate(hidden, curve, visible)
    assert dmax <= 0.5 and cov >= 0.98
    full = extract_contour(render(curve=curve), closed_hint=False)
    merged = merge_contours(hidden, full)
    assert merged.length >= hidden.length
    assert evaluate(merged, curve)[1] >= 0.98
    assert merge_contours(full, hidden).pieces == full.pieces  # nothing new: unchanged


def test_capture_names_the_camera_without_contour():
    good = render(curve=CASES["line"][0])
    out = capture_contours({"left": good, "right": good})
    assert set(out) == {"left", "right"}
    with pytest.raises(VisionError, match="camera 'right'.*no contour"):
        capture_contours({"left": good, "right": render(tip=(300, 200, 6))})


@pytest.mark.parametrize(
    "bad,msg",
    [
        (np.zeros((480, 640, 3), np.float32), "dtype must be uint8"),
        (np.zeros((480, 640), np.uint8), r"shape \(H, W, 3\)"),
        (np.zeros((480, 640, 4), np.uint8), r"shape \(H, W, 3\)"),
        ([[1, 2, 3]], "numpy array"),
    ],
)
def test_bad_input(bad, msg):
    with pytest.raises(VisionError, match=msg):
        segment_tip(bad, camera="left")
    with pytest.raises(VisionError, match="camera 'left'"):
        extract_contour(bad, camera="left")


def test_polyline_wrapping():
    obs = extract_contour(render(curve=CASES["ellipse"][0]), closed_hint=True)
    pl = obs.polylines[0]
    assert pl.closed and abs(pl.length - obs.pieces[0].length) < 1e-6
    near = pl.nearest(np.array([320.4 + 150.0, 240.2]))
    assert near.distance <= 0.5
