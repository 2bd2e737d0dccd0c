"""``cowin evaluate {kitti,masks,waymo,checkpoint}``: score predictions or a checkpoint."""

import typer

from cowin.cli import eval_checkpoint_cmd, eval_kitti_cmd, eval_masks_cmd, eval_waymo_cmd

app = typer.Typer(help="Score predictions with the paper's metrics.", no_args_is_help=True)
app.command("kitti")(eval_kitti_cmd.evaluate_kitti)
app.command("masks")(eval_masks_cmd.evaluate_masks)
app.command("waymo")(eval_waymo_cmd.evaluate_waymo)
app.command("checkpoint")(eval_checkpoint_cmd.evaluate_checkpoint)
