"""Analyse a tseng1991 bag: the accuracy of the measured faces against the ground truth.

From the bag alone: the trials (one pose each, ``ilc/reference`` holds its frame schedule:
the image noise of every frame), the frames (``laser/image_raw``), the faces the node published
(``laser/faces``), the true faces (``laser/ground_truth``, with the sizes of the true faces from
the scene's trial status), the node's per-pose figures (``<laser_grid>/iteration``: every route
it measured, time per image) and the markers (``laser/markers``) for the figure.

The route the node published is evaluated from ``laser/faces``; the other routes (when the node
measured them, ``all_routes``) from its figures. Matching and errors:
:mod:`ilc_ros.systems.tseng1991.core.scenario` (geometry only: found centroid on the true
plane). ``ilc_analyze BAG`` runs it.
"""

import os

import numpy as np

from ilc_ros.bag.trials import finite, load_trials, skipped_line, stamp_ns
from ilc_ros.core.errors import BagError
from ilc_ros.systems.tseng1991 import SYSTEM
from ilc_ros.systems.tseng1991.core.scenario import (accuracy_rows, faces_of_figures,
                                                     format_rows_summary, summarize_rows,
                                                     TrueFace)

TARGET_DEG, TARGET_PCT = 0.5, 0.5      # issue 7: refined estimator, clean images, medians


def quaternion_matrix(x, y, z, w):
    """Rotation matrix (3, 3) of a unit quaternion (x, y, z, w)."""
    q = np.array([x, y, z, w], dtype=float)
    q /= np.linalg.norm(q)
    x, y, z, w = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def _poses(msg):
    """Parser for :meth:`BagTrials.samples`: ``[(normal, centroid)]`` of a PoseArray, or None."""
    out = []
    for pose in msg.poses:
        o, p = pose.orientation, pose.position
        q, c = (o.x, o.y, o.z, o.w), (p.x, p.y, p.z)
        if not (finite(q) and finite(c)) or abs(np.linalg.norm(q) - 1.0) > 1e-3:
            return None
        out.append((quaternion_matrix(*q)[:, 2], np.array(c, dtype=float)))
    return stamp_ns(msg.header.stamp), out


def _truths(poses, values):
    """Return the true faces of ground-truth poses, sized by the trial status (else inf)."""
    radius = values.get('truth_radius') or []
    points = values.get('truth_points') or []
    ids = values.get('truth_face_id') or []
    same = len(radius) == len(poses) == len(points) == len(ids)
    out = []
    for i, (n, c) in enumerate(poses):
        out.append(TrueFace(int(ids[i]) if same else i, n, -float(n @ c), c, np.zeros(3),
                            int(points[i]) if same else 0,
                            float(radius[i]) if same else float('inf')))
    return out


def load_laser_bag(path, allow_truncated=False):
    """Return a dict: trials, per-frame measurements, the accuracy rows, camera, settings."""
    bag = load_trials(path, allow_truncated=allow_truncated, expect_system=SYSTEM.name,
                      sample_topic='laser/image_raw')
    for name in ('laser/faces', 'laser/ground_truth'):
        if bag.topic(name) not in bag.reader.topics:
            raise BagError(f'{path} is not a {SYSTEM.name} bag: {name} is missing')
    grid = bag.settings(SYSTEM.node('controller').executable)
    route = grid.get('route', 'refine')
    faces, truths = {}, {}
    for tr, k, value in bag.samples('laser/faces', _poses):
        faces[(tr.index, k)] = value
    for tr, k, value in bag.samples('laser/ground_truth', _poses):
        truths[(tr.index, k)] = value
    frames, trials = [], []
    for tr in bag.trials:
        noise = tr.positions[:, 0].tolist() if tr.positions.shape[1] else []
        # A pose that did not complete (the scene aborted it, the recording ends in it) has no
        # frames here, and its reason says why.
        trials.append({'index': tr.index, 'start_ns': tr.start_ns, 'dt_ns': tr.dt_ns,
                       'status': tr.status, 'values': tr.status_values, 'figures': tr.figures,
                       'iteration': tr.iteration, 'noise_sigma': noise, 'reason': tr.reason})
        if not tr.complete:
            continue
        fig = tr.figures or {}
        for k in range(tr.n_samples):
            if (tr.index, k) not in faces or (tr.index, k) not in truths:
                continue
            found = {route: faces[(tr.index, k)]}
            for r in fig.get('routes') or []:
                if r != route:
                    found[r] = faces_of_figures(fig, r, k)
            frames.append({'pose': tr.index, 'frame': k, 'noise_sigma': float(noise[k]),
                           'stamp_ns': tr.start_ns + k * tr.dt_ns,
                           'truths': _truths(truths[(tr.index, k)], tr.status_values),
                           'found': found,
                           'published_vs_figures': _agreement(faces[(tr.index, k)], fig,
                                                              route, k)})
    rows, extra = accuracy_rows(frames)
    camera = None
    info = bag.topic('laser/camera_info')
    if info in bag.reader.topics:
        for _, _, _, msg in bag.reader.messages([info]):
            camera = {'K': np.asarray(msg.k, dtype=float).reshape(3, 3),
                      'width': int(msg.width), 'height': int(msg.height)}
            break
    times, cpu = _per_image(trials, 'time_ms'), _per_image(trials, 'cpu_ms')
    return {'path': str(path), 'bag': bag, 'trials': trials, 'frames': frames, 'rows': rows,
            'extra': extra, 'summary': summarize_rows(rows, extra), 'route': route,
            'camera': camera, 'time_ms': times, 'cpu_ms': cpu, 'run': bag.run,
            'custom_data': bag.custom_data}


def _per_image(trials, key):
    """Every number of a per-frame figure (``time_ms``, ``cpu_ms``) over the trials."""
    return [t for tr in trials if tr['figures'] for t in tr['figures'].get(key) or []
            if isinstance(t, (int, float))]


def _agreement(published, figures, route, k):
    """Largest difference between laser/faces and the figures' faces of the route (m or 1)."""
    if not figures:
        return float('nan')
    mine = faces_of_figures(figures, route, k)
    if len(mine) != len(published):
        return float('inf')
    if not mine:
        return 0.0
    return float(max(max(np.max(np.abs(a[0] - b[0])), np.max(np.abs(a[1] - b[1])))
                     for a, b in zip(published, mine)))


def format_laser_table(data):
    """Accuracy table (text): per noise level and route."""
    trials = data['trials']
    done = sum(t['status'] == 'complete' for t in trials)
    lines = [f'{len(trials)} poses ({done} complete), {len(data["frames"])} frames measured; '
             f'laser/faces: route {data["route"]}',
             'found faces against the eligible true faces (laser/ground_truth): normal error '
             '(deg), plane distance error (% of distance), depth error at the face centroid (mm)',
             format_rows_summary(data['summary'])]
    t = np.asarray(data['time_ms'], dtype=float)
    c = np.asarray(data.get('cpu_ms', []), dtype=float)
    if t.size:
        lines.append(f'time per image in the node (parse + pipeline + every route measured): '
                     f'wall median {np.median(t):.0f} ms, p95 {np.percentile(t, 95):.0f} ms, max '
                     f'{t.max():.0f} ms over {t.size} images'
                     + (f'; CPU median {np.median(c):.0f} ms, p95 {np.percentile(c, 95):.0f} ms'
                        if c.size else ''))
    skipped = skipped_line(_skipped(data), what='poses')
    if skipped:
        lines.append(skipped)
    return '\n'.join(lines)


def _skipped(data):
    """``(pose, reason)`` of the poses that did not complete."""
    return [(t['index'], t['reason']) for t in data['trials'] if t['reason']]


def laser_claims(data):
    """Measure the issue's target and the route comparison from the table."""
    if not data['frames']:
        return {}
    s = data['summary']
    out = {'poses': len(data['trials']), 'frames': len(data['frames']),
           'complete': sum(t['status'] == 'complete' for t in data['trials']),
           'skipped': _skipped(data), 'summary': {str(k): v for k, v in s.items()}}
    clean = s.get(0.0, {})
    if 'refine' in clean:
        e = clean['refine']
        out['refine_clean'] = e
        out['claim_target'] = bool(e['normal_deg_median'] <= TARGET_DEG
                                   and e['distance_pct_median'] <= TARGET_PCT)
    if 'vp' in clean and 'direct' in clean:
        out['vp_over_direct'] = clean['vp']['normal_deg_median'] / max(
            clean['direct']['normal_deg_median'], 1e-12)
    agree = [f['published_vs_figures'] for f in data['frames']
             if not np.isnan(f['published_vs_figures'])]
    if agree:
        out['published_vs_figures_max'] = float(max(agree))
    for key in ('time_ms', 'cpu_ms'):
        t = np.asarray(data.get(key, []), dtype=float)
        if t.size:
            out[f'{key}_median'] = float(np.median(t))
            out[f'{key}_p95'] = float(np.percentile(t, 95))
    return out


def format_laser_claims(c):
    """Format :func:`laser_claims`."""
    if not c:
        return ''
    lines = []
    if c.get('skipped'):
        lines.append(f'{len(c["skipped"])} of {c["poses"]} poses not completed: skipped (their '
                     'reasons are in the table above)')
    if 'refine_clean' in c:
        e = c['refine_clean']
        lines.append(f'target (refine, clean frames, medians <= {TARGET_DEG} deg and '
                     f'<= {TARGET_PCT} %): normal {e["normal_deg_median"]:.3f} deg, distance '
                     f'{e["distance_pct_median"]:.3f} % -> '
                     f'{"met" if c["claim_target"] else "NOT met"} '
                     f'({e["found_share"] * 100:.0f} % of {e["n_eligible"]} eligible faces '
                     'found)')
    if 'vp_over_direct' in c:
        lines.append(f'vanishing points vs direct line directions (clean): median normal error '
                     f'{c["vp_over_direct"]:.1f}x larger')
    if 'published_vs_figures_max' in c:
        lines.append(f"laser/faces vs the node's figures: largest difference "
                     f'{c["published_vs_figures_max"]:.2g}')
    return '\n'.join(lines)


def write_laser_csv(data, path):
    """One row per (pose, frame, route, eligible true face).

    A pose that did not complete is one row with ``completed`` false, its ``reason`` and
    empty figures.
    """
    import csv
    keys = ('normal_deg', 'distance_pct', 'distance_mm', 'depth_mm')
    rows = [(r['pose'], 0, r) for r in data['rows']]
    rows += [(pose, -1, {'pose': pose, 'reason': why}) for pose, why in _skipped(data)]
    with open(path, 'w', encoding='utf-8', newline='') as f:
        writer = csv.writer(f)
        writer.writerow(['pose', 'completed', 'reason', 'frame', 'noise_sigma', 'route', 'face',
                         'true_points', 'found', *keys])
        for _, _, r in sorted(rows, key=lambda x: x[:2]):
            if 'reason' in r:
                writer.writerow([str(r['pose']), 'false', r['reason']] + [''] * (6 + len(keys)))
                continue
            writer.writerow([str(r['pose']), 'true', '', str(r['frame']), repr(r['noise_sigma']),
                             r['route'], str(r['face']), str(r['true_points']), str(r['found']),
                             *(repr(float(r[k])) if k in r else '' for k in keys)])


def _frame_image(data, stamp):
    bag = data['bag']
    topic = bag.topic('laser/image_raw')
    for _, _, _, msg in bag.reader.messages([topic]):
        if stamp_ns(msg.header.stamp) != stamp or msg.encoding != 'mono8':
            continue
        raw = np.frombuffer(bytes(msg.data), dtype=np.uint8)
        if raw.size != msg.height * msg.step:
            continue
        return raw.reshape(msg.height, msg.step)[:, :msg.width]
    return None


def _frame_markers(data, stamp):
    """Grid points (list of (n, 3)) and normal arrows (list of (2, 3)) of one frame."""
    bag = data['bag']
    topic = bag.topic('laser/markers')
    points, arrows = [], []
    if topic not in bag.reader.topics:
        return points, arrows
    for _, _, _, msg in bag.reader.messages([topic]):
        if not msg.markers or stamp_ns(msg.markers[0].header.stamp) != stamp:
            continue
        for m in msg.markers:
            pts = np.array([[p.x, p.y, p.z] for p in m.points], dtype=float).reshape(-1, 3)
            if m.type == 8 and len(pts):           # POINTS
                points.append(pts)
            elif m.type == 0 and len(pts) == 2:    # ARROW
                arrows.append(pts)
        break
    return points, arrows


def plot_laser(data, path):
    """Draw a frame with its grid points and normals, and the errors against the noise."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    if not data['frames']:
        raise BagError(f'{data["path"]}: no measured frame to plot')
    fig, axes = plt.subplots(2, 2, figsize=(13, 10), constrained_layout=True)
    first = data['frames'][0]
    ax = axes[0, 0]
    img = _frame_image(data, first['stamp_ns'])
    cam = data['camera']
    if img is not None:
        ax.imshow(img, cmap='gray', vmin=0, vmax=255)
    if cam is not None:
        K = cam['K']

        def project(X):
            X = np.asarray(X, dtype=float).reshape(-1, 3)
            return np.column_stack((K[0, 0] * X[:, 0] / X[:, 2] + K[0, 2],
                                    K[1, 1] * X[:, 1] / X[:, 2] + K[1, 2]))

        points, arrows = _frame_markers(data, first['stamp_ns'])
        colours = plt.cm.tab10(np.arange(10))
        for i, pts in enumerate(points):
            px = project(pts)
            ax.plot(px[:, 0], px[:, 1], '.', ms=2.5, color=colours[i % 10])
        for i, a in enumerate(arrows):
            px = project([a[0], a[0] + 3.0 * (a[1] - a[0])])     # drawn 15 cm long
            ax.annotate('', xy=px[1], xytext=px[0],
                        arrowprops={'arrowstyle': '->', 'color': 'yellow', 'lw': 2})
        ax.set_xlim(0, cam['width'])
        ax.set_ylim(cam['height'], 0)
    ax.set_title(f'pose {first["pose"]}, frame {first["frame"]} (noise '
                 f'{first["noise_sigma"]:g}): grid points per face, normals (15 cm)', fontsize=10)
    summary = data['summary']
    sigmas = list(summary)
    routes = list(dict.fromkeys(r for per in summary.values() for r in per))
    for ax, key, label in ((axes[0, 1], 'normal_deg', 'normal error (deg)'),
                           (axes[1, 0], 'distance_pct', 'distance error (% of distance)')):
        for j, route in enumerate(routes):
            med = [summary[s].get(route, {}).get(f'{key}_median', np.nan) for s in sigmas]
            p95 = [summary[s].get(route, {}).get(f'{key}_p95', np.nan) for s in sigmas]
            x = np.asarray(sigmas, dtype=float) + 0.06 * (j - len(routes) / 2)
            ax.semilogy(x, med, 'o-', label=f'{route} median')
            ax.semilogy(x, p95, 'v:', color=ax.lines[-1].get_color(), alpha=0.7,
                        label=f'{route} p95')
        ax.set_xlabel('image noise (grey levels)')
        ax.set_ylabel(label)
        ax.set_title(f'{label} against image noise', fontsize=10)
        ax.grid(alpha=0.3, which='both')
        ax.legend(fontsize=7, ncol=2)
    ax = axes[1, 1]
    route = data['route']
    per_pose = {}
    for r in data['rows']:
        if r['route'] == route and r['found']:
            per_pose.setdefault(r['noise_sigma'], []).append((r['pose'], r['normal_deg'],
                                                              r['distance_pct']))
    for s, vals in sorted(per_pose.items()):
        v = np.array(vals)
        ax.plot(v[:, 1], v[:, 2], 'o', ms=4, alpha=0.7, label=f'noise {s:g}')
    ax.set_xlabel('normal error (deg)')
    ax.set_ylabel('distance error (%)')
    ax.set_title(f'every found face, route {route} (laser/faces)', fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    skipped = len(_skipped(data))
    fig.suptitle('Tseng-Chen laser grid: faces measured over ROS against the ground truth '
                 f'({os.path.basename(data["path"].rstrip(os.sep))})'
                 + (f'; {skipped} poses not completed, not shown' if skipped else ''),
                 fontsize=12)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# The analysis interface every system offers (see ilc_ros.systems.base.SystemSpec.analysis).
load = load_laser_bag
table = format_laser_table
claims = laser_claims
format_claims = format_laser_claims
write_csv = write_laser_csv
figure = plot_laser
