# Trains (or resumes) a run with its checkpoints in an object store, so any node can continue it.
# kubectl apply -f pipeline/k8s/train-job.yaml, after the dataset's manifest job.
# Edit the image, the config map, the dataset and checkpoint URLs, and the run name.
# A pod that is evicted or preempted gets SIGTERM: lodestar train checkpoints after its current
# step and exits 75, which the Job ignores (a new pod resumes from the store, bit-exactly);
# exit 3 (a bad config, or a run whose checkpoint disagrees with it) fails the Job at once.
apiVersion: batch/v1
kind: Job
metadata:
  name: lodestar-train
spec:
  backoffLimit: 4
  podFailurePolicy:
    rules:
      - action: FailJob
        onExitCodes:
          containerName: trainer
          operator: In
          values: [3]
      - action: Ignore
        onExitCodes:
          containerName: trainer
          operator: In
          values: [75]
      - action: Ignore
        onPodConditions:
          - type: DisruptionTarget
  template:
    spec:
      restartPolicy: Never
      # Time for the current step and the checkpoint's upload after SIGTERM.
      terminationGracePeriodSeconds: 300
      containers:
        - name: trainer
          image: lodestar:latest   # Dockerfile at the repo root; push to your registry
          args: ["train", "--config", "/config/pipeline.toml", "--data", "s3://datasets/default",
                 "--checkpoints", "s3://runs", "--run", "default", "--resume"]
          envFrom:
            # AWS_* (or GOOGLE_*, AZURE_*) for the object store.
            - secretRef: { name: lodestar-s3 }
          env:
            - name: RAYON_NUM_THREADS
              value: "2"
          resources:
            requests: { cpu: "2", memory: "2Gi" }
            limits: { memory: "4Gi" }
          volumeMounts:
            - { name: config, mountPath: /config }
      volumes:
        - name: config
          configMap: { name: lodestar-pipeline }
