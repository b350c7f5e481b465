#!/usr/bin/env python3
"""Sharded training on Dask: extract features and train one partial model per shard of an
image folder on the workers, then merge them (SPEC §4.1: the statistics add exactly).

    python3 examples/dask_train.py DIR/<label>/<images> out.vctx [--scheduler tcp://host:8786]

Without --scheduler it starts a distributed.LocalCluster; with it, the same code runs on a
real cluster (the workers need vctx and the images' folder).
"""
import argparse
import os

import vctx


def labelled(folder):
    """(path, label) of DIR/<label>/<images>, sorted."""
    items = []
    for label in sorted(os.listdir(folder)):
        d = os.path.join(folder, label)
        if os.path.isdir(d) and not label.startswith("."):
            for f in sorted(os.listdir(d)):
                if not f.startswith("."):
                    items.append((os.path.join(d, f), label))
    return items


def train_shard(items, config_toml):
    """A partial model of one shard, as model-file bytes (picklable)."""
    import cv2

    ex = vctx.Extractor(config_toml, threads=1)
    model = vctx.Model(config_toml)
    if items:
        feats = ex.extract_batch([cv2.imread(p, cv2.IMREAD_GRAYSCALE) for p, _ in items])
        model.train(feats, [label for _, label in items])
    return model.to_bytes()


def merge(parts, config_toml):
    model = vctx.Model(config_toml)
    for b in parts:
        model.merge(vctx.Model.from_bytes(b))
    return model


def sharded(client, items, config_toml, shards):
    chunks = [items[i::shards] for i in range(shards)]
    futures = client.map(train_shard, chunks, config_toml=config_toml)
    return merge(client.gather(futures), config_toml)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("folder")
    ap.add_argument("output")
    ap.add_argument("--scheduler", help="a Dask scheduler address (default: a LocalCluster)")
    ap.add_argument("--shards", type=int, default=4)
    ap.add_argument("--config", help="a TOML configuration file")
    a = ap.parse_args()
    from distributed import Client, LocalCluster

    config = open(a.config).read() if a.config else ""
    client = Client(a.scheduler) if a.scheduler else Client(LocalCluster(n_workers=2, threads_per_worker=1))
    model = sharded(client, labelled(a.folder), config, a.shards)
    model.save(a.output)
    print(f"merged {a.shards} shards into {a.output}: {len(model.classes)} classes, {sum(model.counts)} samples")


if __name__ == "__main__":
    main()
