# The merge step after the Indexed Job has completed: the same summary, byte for byte, as an
# unsharded run, and the HTML page.
apiVersion: batch/v1
kind: Job
metadata:
  name: evdp-study-merge
spec:
  backoffLimit: 0
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: evdp
          image: evdp-twin:latest
          command: ["evdp"]
          args: ["study", "merge", "/shards", "--json", "/shards/merged.json", "--out", "/shards/report", "--quiet"]
          volumeMounts:
            - { name: shards, mountPath: /shards }
      volumes:
        - name: shards
          persistentVolumeClaim: { claimName: evdp-shards }
