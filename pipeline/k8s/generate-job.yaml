# One Indexed Job: completion index = shard index (JOB_COMPLETION_INDEX), one pod per shard.
# kubectl apply -f pipeline/k8s/generate-job.yaml; then the manifest job (manifest-job.yaml).
# Edit the image, the config map and the dataset URL (s3://…, gs://… or a shared volume).
apiVersion: batch/v1
kind: Job
metadata:
  name: lodestar-generate
spec:
  completionMode: Indexed
  completions: 64          # = dataset.num_shards
  parallelism: 16
  backoffLimitPerIndex: 2  # retry a failed shard twice, on its own
  maxFailedIndexes: 8
  podFailurePolicy:
    rules:
      # Exit 3 = bad config or a shard committed by another config: retrying cannot help.
      - action: FailIndex
        onExitCodes:
          containerName: worker
          operator: In
          values: [3]
      - action: Ignore
        onPodConditions:
          - type: DisruptionTarget
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: worker
          image: lodestar:latest   # Dockerfile at the repo root; push to your registry
          args: ["generate", "--config", "/config/pipeline.toml", "--out", "/data/dataset",
                 "--num-shards", "64", "--shard-index", "auto"]
          envFrom:
            # AWS_* (or GOOGLE_*, AZURE_*) for an object-store destination; optional.
            - secretRef: { name: lodestar-s3, optional: true }
          env:
            - name: RAYON_NUM_THREADS
              value: "1"
          resources:
            requests: { cpu: "1", memory: "512Mi" }
            limits: { memory: "1Gi" }
          volumeMounts:
            - { name: config, mountPath: /config }
            - { name: data, mountPath: /data }
      volumes:
        - name: config
          configMap: { name: lodestar-pipeline }
        - name: data
          persistentVolumeClaim: { claimName: lodestar-datasets }
