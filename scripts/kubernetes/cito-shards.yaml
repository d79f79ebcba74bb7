# A cito run in 4 shards as a Kubernetes Indexed Job, then the merge as a second Job.
#
# Kubernetes sets JOB_COMPLETION_INDEX (0..completions-1) in each pod of an Indexed Job;
# `cito run --shard auto/4` reads it and writes its partial file to the shared volume.
# Keep `completions` and the N of `--shard auto/N` equal.
#
#   kubectl apply -f cito-shards.yaml            # the PVC, the shards Job and the merge Job
#   kubectl wait --for=condition=complete job/cito-shards --timeout=24h
#   kubectl logs job/cito-merge                  # the merge waits for all 4 partial files
#
# Assumed: an image `cito:latest` with the `cito` binary on PATH and the scenarios under
# /data/scenarios (for example `cargo build --release` copied into a Debian slim image),
# and a storage class that offers ReadWriteMany volumes (NFS, CephFS, a cloud file store).
# A failed shard is retried by the Job (backoffLimitPerIndex); a shard that keeps failing
# leaves its index missing, and `cito merge` names it: run that index again and re-merge.
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: cito-parts
spec:
  accessModes: [ReadWriteMany]
  resources:
    requests:
      storage: 1Gi
---
apiVersion: batch/v1
kind: Job
metadata:
  name: cito-shards
spec:
  completionMode: Indexed
  completions: 4
  parallelism: 4
  backoffLimitPerIndex: 2
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: shard
          image: cito:latest
          command: ["sh", "-c"]
          args:
            - >-
              cito run /data/scenarios/paper-quadratic-target.toml
              --sampler closed-loop --paths 1000000 --seed 1
              --shard auto/4 --out /parts/part-$JOB_COMPLETION_INDEX.parquet
          resources:
            requests: {cpu: "2", memory: 1Gi}
          volumeMounts:
            - {name: parts, mountPath: /parts}
      volumes:
        - name: parts
          persistentVolumeClaim: {claimName: cito-parts}
---
apiVersion: batch/v1
kind: Job
metadata:
  name: cito-merge
spec:
  backoffLimit: 0
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: merge
          image: cito:latest
          command: ["sh", "-c"]
          args:
            - >-
              until [ "$(ls /parts/part-*.parquet 2>/dev/null | wc -l)" -ge 4 ]; do sleep 10; done;
              cito merge /parts/part-*.parquet --out /parts/stats.parquet
          volumeMounts:
            - {name: parts, mountPath: /parts}
      volumes:
        - name: parts
          persistentVolumeClaim: {claimName: cito-parts}
