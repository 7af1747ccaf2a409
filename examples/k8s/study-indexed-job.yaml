# A sharded evdp Monte Carlo study as a Kubernetes Indexed Job: pod k of `completions` runs
# shard k (evdp reads the 0-based JOB_COMPLETION_INDEX that the Job controller sets), and every
# pod writes its case files to the shared volume. A pod that fails is retried (backoffLimit)
# and computes only its missing cases.
#
#   kubectl apply -f study-indexed-job.yaml
#   kubectl wait --for=condition=complete --timeout=2h job/evdp-study
#   kubectl apply -f merge-job.yaml
apiVersion: batch/v1
kind: Job
metadata:
  name: evdp-study
spec:
  completionMode: Indexed
  completions: 8          # N shards: keep equal to the --shard count below
  parallelism: 8
  backoffLimit: 16
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: evdp
          image: evdp-twin:latest        # an image with the evdp binary on PATH
          command: ["evdp"]
          args: ["study", "uncertainty", "--param", "motor.kt,motor.inertia",
                 "--samples", "10000", "--shard", "8", "--out", "/shards", "--jobs", "1", "--quiet"]
          resources:
            requests: { cpu: "1", memory: 256Mi }
          volumeMounts:
            - { name: shards, mountPath: /shards }
      volumes:
        - name: shards
          persistentVolumeClaim: { claimName: evdp-shards }   # ReadWriteMany
