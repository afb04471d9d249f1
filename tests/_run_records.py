"""Run configs and evaluation records in the grid's on-disk layout, for the tests of what reads them."""

from gap_rl.grid.spec import Run, config_hash, run_id


def run_config(method: str, seed: int = 0) -> dict:
    return {"task": "can", "method": method, "backbone": "vc1", "num_demos": 30, "seed": seed,
            "weights": "pretrained", "eval": {"episodes": 4, "seed": 100}}


def evaluation_record(run: str, first: int, success: list[bool]) -> dict:
    """A ``gap-evaluate --out`` record of ``run``'s policy on seeds ``first`` onwards."""
    return {"policy": f"results/g/{run}/policy", "episode_success": success,
            "seeds": list(range(first, first + len(success))), "episodes": len(success),
            "successes": sum(success), "success_rate": sum(success) / len(success)}


def grid_run(cfg: dict) -> Run:
    """``cfg`` as the grid expands it: the config with its id and hash."""
    return Run(config=cfg, id=run_id(cfg), hash=config_hash(cfg))
