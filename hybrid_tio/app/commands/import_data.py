"""``hybrid-tio import rosbag|folder``: convert real recordings into the sequence format (docs/format.md)."""
from __future__ import annotations

from pathlib import Path

import click

from hybrid_tio.importers.common import ImportReport

_SENSORS_HELP = ("YAML with sensor metadata the data lacks (layout of 'sensors:' in sequence.yaml; units as there: "
                 "Hz, px, rad s^-1 Hz^-1/2, m s^-2 Hz^-1/2, 4x4 T_body_sensor in m) and optional T_gt_body (4x4, m).")


_FORCE_HELP = ("Replace --out when it is a non-empty folder (the new sequence is built beside it and swapped in only "
               "when the import succeeds).")


def _finish(report: ImportReport) -> None:
    for w in report.warnings:
        click.echo(f"warning: {w}", err=True)
    click.echo(report.format_text())


@click.group("import")
def import_group() -> None:
    """Import a ROS bag or a dataset folder as a sequence."""


@import_group.command("rosbag")
@click.argument("bag", type=click.Path(path_type=Path))
@click.option("--out", required=True, type=click.Path(path_type=Path), help="Sequence folder to write.")
@click.option("--thermal-topic", default=None,
              help="sensor_msgs/Image topic (mono16/mono8); default /flir_boson/image_raw.")
@click.option("--imu-topic", default=None, help="sensor_msgs/Imu topic (rad s^-1, m s^-2); default /imu/data.")
@click.option("--rgb-topic", default=None,
              help="sensor_msgs/Image topic (rgb8/bgr8); default /camera/color/image_raw if present; 'none' to skip.")
@click.option("--foot-imu-topic", default=None, help="sensor_msgs/Imu topic of a foot-mounted IMU (rad s^-1, m s^-2).")
@click.option("--gt-topic", default=None,
              help="PoseStamped or Odometry topic (m); default /odom if present; 'none' to skip.")
@click.option("--sensors", "sensors_yaml", type=click.Path(path_type=Path), default=None, help=_SENSORS_HELP)
@click.option("--name", default=None, help="Sequence name; default the bag's name.")
@click.option("--platform", type=click.Choice(["handheld", "robot"]), default="handheld", show_default=True,
              help="Carrier of the sensors.")
@click.option("--force", is_flag=True, help=_FORCE_HELP)
def rosbag(bag: Path, out: Path, thermal_topic, imu_topic, rgb_topic, foot_imu_topic, gt_topic, sensors_yaml, name,
           platform,
           force) -> None:
    """Convert a ROS1 .bag file or a ROS2 bag folder (no ROS install needed); header stamps are used."""
    from hybrid_tio.importers.rosbag import import_rosbag

    _finish(import_rosbag(bag, out, thermal_topic=thermal_topic, imu_topic=imu_topic, rgb_topic=rgb_topic,
                          foot_imu_topic=foot_imu_topic, gt_topic=gt_topic, sensors_yaml=sensors_yaml, name=name,
                          platform=platform, force=force))


@import_group.command("folder")
@click.argument("src", type=click.Path(path_type=Path))
@click.option("--out", required=True, type=click.Path(path_type=Path), help="Sequence folder to write.")
@click.option("--layout", type=click.Choice(["auto", "euroc", "png"]), default="auto", show_default=True,
              help="euroc: mav0/<cam>, imu0, state_groundtruth_estimate0; png: PNG folder + --stamps + --imu.")
@click.option("--thermal-cam", default="cam0", show_default=True,
              help="EuRoC camera folder holding the thermal images.")
@click.option("--rgb-cam", default=None, help="EuRoC camera folder holding RGB images (optional).")
@click.option("--stamps", type=click.Path(path_type=Path), default=None,
              help="png layout: timestamp file, 'stamp' per sorted PNG or 'stamp filename' per line.")
@click.option("--stamp-unit", type=click.Choice(["auto", "ns", "us", "s"]), default="auto", show_default=True,
              help="Unit of --stamps; auto assumes epoch times (>=1e17 ns, >=1e14 us, else s).")
@click.option("--imu", "imu_csv", type=click.Path(path_type=Path), default=None,
              help="IMU CSV: ns, gyro x y z (rad s^-1), accel x y z (m s^-2); EuRoC default imu0/data.csv.")
@click.option("--gt", type=click.Path(path_type=Path), default=None,
              help="Ground truth: TUM (s, m, qx qy qz qw) or EuRoC CSV (ns, m, qw qx qy qz); EuRoC default "
                   "state_groundtruth_estimate0.")
@click.option("--sensors", "sensors_yaml", type=click.Path(path_type=Path), default=None, help=_SENSORS_HELP)
@click.option("--name", default=None, help="Sequence name; default the folder's name.")
@click.option("--platform", type=click.Choice(["handheld", "robot"]), default="handheld", show_default=True,
              help="Carrier of the sensors.")
@click.option("--force", is_flag=True, help=_FORCE_HELP)
def folder(src: Path, out: Path, layout, thermal_cam, rgb_cam, stamps, stamp_unit, imu_csv, gt, sensors_yaml, name,
           platform, force) -> None:
    """Convert a EuRoC-style folder or a folder of 16-bit thermal PNGs (MS2/ViViD style)."""
    from hybrid_tio.importers.folder import import_folder

    _finish(import_folder(src, out, layout=layout, thermal_cam=thermal_cam, rgb_cam=rgb_cam, stamps=stamps,
                          stamp_unit=stamp_unit, imu_csv=imu_csv, gt=gt, sensors_yaml=sensors_yaml, name=name,
                          platform=platform, force=force))
