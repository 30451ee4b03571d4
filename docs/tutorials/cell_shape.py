# # The shape of a cell over time, from its ParaView files
#
# Reads the network's snapshots that `fem-poroib run SCENE --output DIR` writes (DIR/NAME.pvd and
# one .vtu per snapshot, which meshio reads) and prints, every few snapshots, the cell's centre,
# the angle of its long axis against x and its aspect ratio (length over width along its two
# principal axes: the eigenvalues of the nodes' covariance).
#
#     .venv/bin/python docs/tutorials/cell_shape.py out/capsule [--network cytoskeleton] [--every 20]

import argparse
import math
import xml.etree.ElementTree as ElementTree
from pathlib import Path

import meshio
import numpy as np


def snapshots(folder, network):
    """(time, .vtu path) of every snapshot listed in folder/network.pvd."""
    collection = ElementTree.parse(Path(folder) / f"{network}.pvd").getroot()
    return [(float(d.get("timestep")), Path(folder) / d.get("file")) for d in collection.iter("DataSet")]


def shape(path):
    """Centre, long-axis angle (degrees in (-90, 90]) and aspect ratio of the network in one snapshot."""
    mesh = meshio.read(path)
    X = (mesh.points + mesh.point_data["displacement"])[:, :2]  # reference position + displacement
    centre = X.mean(axis=0)
    values, vectors = np.linalg.eigh(np.cov((X - centre).T))
    long_axis = vectors[:, 1]
    angle = math.degrees(math.atan2(long_axis[1], long_axis[0]))
    angle = angle - 180 if angle > 90 else angle + 180 if angle <= -90 else angle
    return centre, angle, math.sqrt(values[1] / values[0])


def main():
    parser = argparse.ArgumentParser(description="a cell's centre, orientation and aspect ratio over time")
    parser.add_argument("folder", help="the --output folder of fem-poroib run")
    parser.add_argument("--network", default="cytoskeleton", help="the network's name in the scene")
    parser.add_argument("--every", type=int, default=20, help="print every this many snapshots")
    args = parser.parse_args()
    found = snapshots(args.folder, args.network)
    print("     t   centre x   centre y   angle (deg)   aspect")
    for i, (t, path) in enumerate(found):
        if i % args.every == 0 or i == len(found) - 1:
            (x, y), angle, aspect = shape(path)
            print(f"{t:6.2f}   {x:8.3f}   {y:8.3f}   {angle:11.2f}   {aspect:6.3f}")


if __name__ == "__main__":
    main()
