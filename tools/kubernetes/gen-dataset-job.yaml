# A dataset as a Kubernetes indexed Job: one worker per completion index,
# each making the shards i with i mod N = I; then run `gen-dataset manifest`
# once (a second Job, or by hand) when every pod has succeeded.
# The image holds the tools (target/release/*) and the recipe; /data is a
# volume every pod mounts. Not run by the test suite (tests/slurm.rs runs
# the Slurm equivalent).
apiVersion: batch/v1
kind: Job
metadata:
  name: gen-dataset
spec:
  completionMode: Indexed
  completions: 64
  parallelism: 64
  backoffLimitPerIndex: 3
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: worker
          image: activetouch:latest
          command: ["sh", "-c"]
          args:
            - >-
              gen-dataset --recipe datasets/paper.toml --out /data/paper/dataset
              --shard-index "$JOB_COMPLETION_INDEX" --num-shards 64 --threads 4
          resources:
            requests: {cpu: "4", memory: 8Gi}
          volumeMounts:
            - {name: data, mountPath: /data}
      volumes:
        - name: data
          persistentVolumeClaim: {claimName: activetouch-data}
