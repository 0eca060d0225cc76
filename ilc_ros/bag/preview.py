"""A preview of what a bag shows in a viewer, drawn with matplotlib (ours, not Foxglove's).

    python -m ilc_ros.bag.preview BAG OUT.png

Left: the arm as a stick figure (every link's origin, parent to child) from the bag's ``/tf`` and
``/tf_static`` at a few instants spread over the bag; right: the per-trial rms
position error from ``ilc/metrics``. The figure says in its title that it is this package's
rendering of the recorded transforms, not a screenshot of Foxglove.
"""

import sys

import numpy as np

from ilc_ros import interface
from ilc_ros.bag import open_bag
from ilc_ros.core.errors import IlcError


def _pose(t):
    from ilc_ros.core.tf import Transform
    p, r = t.transform.translation, t.transform.rotation
    return Transform(t.header.frame_id, t.child_frame_id, (p.x, p.y, p.z), (r.x, r.y, r.z, r.w))


def stick_figures(reader, n_frames=6):
    """Return ``[(stamp_ns, [(parent xyz, child xyz)])]`` of ``n_frames`` instants of ``/tf``."""
    from ilc_ros.core.tf import compose
    static = [_pose(t) for *_, m in reader.messages('/tf_static') for t in m.transforms]
    frames = sorted(((m.transforms[0].header.stamp.sec * 10**9
                      + m.transforms[0].header.stamp.nanosec, [_pose(t) for t in m.transforms])
                     for *_, m in reader.messages('/tf') if m.transforms), key=lambda f: f[0])
    if not frames:
        raise IlcError('the bag has no /tf (a system without robot_description, or an older '
                       'bag)')
    picks = np.unique(np.linspace(0, len(frames) - 1, n_frames).round().astype(int))
    out = []
    for i in picks:
        stamp, moving = frames[i]
        chain = moving + static
        children = {t.child: t.parent for t in chain}
        root = next(p for p in children.values() if p not in children)
        where = {root: np.zeros(3)}
        for link in children:
            where[link] = compose(chain, root, link)[:3, 3]
        out.append((stamp, [(where[p], where[c]) for c, p in children.items()]))
    return out


def errors(reader):
    """Return ``(iterations, rms_e (n, joints))`` from the controller's iteration reports."""
    its, rms = [], []
    topic = next((t for t in reader.topics if t.endswith('/' + interface.METRICS)), None)
    for *_, m in (reader.messages(topic) if topic else ()):
        for s in m.status:
            if interface.status_kind(s.name) != interface.ITERATION:
                continue
            values = {kv.key: interface.decode_value(kv.value) for kv in s.values}
            if 'rms_e' in values:
                its.append(values['iteration'])
                rms.append(values['rms_e'])
    return np.asarray(its), np.asarray(rms, dtype=float)


def render_preview(bag, out):
    """Draw the preview of ``bag`` into the image file ``out``."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    reader = open_bag(bag)
    figures = stick_figures(reader)
    its, rms = errors(reader)
    fig = plt.figure(figsize=(11, 4.8))
    ax = fig.add_subplot(1, 2, 1, projection='3d')
    colours = plt.cm.viridis(np.linspace(0, 1, len(figures)))
    for (stamp, segments), colour in zip(figures, colours):
        for a, b in segments:
            ax.plot(*zip(a, b), color=colour, lw=2, marker='o', ms=3)
        ax.plot([], [], color=colour, label=f't = {stamp / 1e9:.2f} s')
    ax.set_xlabel('x (m)')
    ax.set_ylabel('y (m)')
    ax.set_zlabel('z (m)')
    ax.legend(fontsize=7, loc='upper left')
    ax.set_title('links from /tf and /tf_static', fontsize=9)
    ax2 = fig.add_subplot(1, 2, 2)
    if len(its):
        for j in range(rms.shape[1]):
            ax2.semilogy(its, rms[:, j], marker='.', label=f'joint {j + 1}')
        ax2.legend()
    ax2.set_xlabel('iteration')
    ax2.set_ylabel('rms position error (rad)')
    ax2.set_title('per-trial error from ilc/metrics', fontsize=9)
    fig.suptitle(f'ilc_ros preview of {bag}: our matplotlib rendering of the recorded topics, '
                 'not a Foxglove screenshot', fontsize=9)
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out


def main(argv=None):
    """Console entry: ``python -m ilc_ros.bag.preview BAG OUT.png``."""
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 2:
        print('usage: python -m ilc_ros.bag.preview BAG OUT.png', file=sys.stderr)
        return 2
    try:
        print(render_preview(*argv))
    except IlcError as exc:
        print(f'preview: error: {exc}', file=sys.stderr)
        return 2
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
