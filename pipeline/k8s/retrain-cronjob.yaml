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
      template:
        spec:
          restartPolicy: Never
          containers:
            - name: retrain
              image: lodestar:latest
              args: ["retrain", "--config", "/etc/lodestar/retrain.toml", "--workdir", "/data"]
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
