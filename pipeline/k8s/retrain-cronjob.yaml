# Scheduled retraining on Kubernetes: one `lodestar retrain` cycle every night. The cycle keeps
# its state on the volume and holds a lock there, and concurrencyPolicy Forbid keeps a second
# cycle from starting while one runs. Apply with `kubectl apply -f pipeline/k8s/retrain-cronjob.yaml`.
apiVersion: batch/v1
kind: CronJob
metadata:
  name: lodestar-retrain
spec:
  schedule: "0 2 * * *"
  concurrencyPolicy: Forbid
  startingDeadlineSeconds: 3600
  successfulJobsHistoryLimit: 7
  failedJobsHistoryLimit: 7
  jobTemplate:
    spec:
      backoffLimit: 2
      podFailurePolicy:
        rules:
          # Exit 3 = a bad config or input: no retry can fix it, so the Job fails at once.
          - action: FailJob
            onExitCodes:
              containerName: retrain
              operator: In
              values: [3]
          # Exit 75 = another cycle holds the lock: not worth a retry now, the next run comes.
          - action: FailJob
            onExitCodes:
              containerName: retrain
              operator: In
              values: [75]
      template:
        spec:
          restartPolicy: Never
          containers:
            - name: retrain
              image: lodestar:latest   # Dockerfile at the repo root; push to your registry
              args: ["retrain", "--config", "/etc/lodestar/retrain.toml", "--workdir", "/data"]
              envFrom:
                # AWS_* (or GOOGLE_*, AZURE_*) for an object-store destination; optional.
                - secretRef: { name: lodestar-s3, optional: true }
              env:
                - name: LODESTAR_LOG
                  value: info
              resources:
                requests: { cpu: "8", memory: 16Gi }
              volumeMounts:
                - { name: data, mountPath: /data }
                - { name: config, mountPath: /etc/lodestar }
          volumes:
            - name: data
              persistentVolumeClaim: { claimName: lodestar-data }
            - name: config
              configMap: { name: lodestar-retrain }
